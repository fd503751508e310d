"""The generative actor of GAC (seed 001) as CuGRO's behaviour model in acting: one-pass IQN candidates
against the diffusion sampler, on a TRAINED CuGRO checkpoint, side by side in one run.

    python benchmarks/bench_iqn_acting.py runs/quality/halfcheetah_vel/collect_0/seed_0/cugro \\
        --datasets runs/quality/halfcheetah_vel/collect_0/datasets --episodes 20 --eval-seed 20000

For every task k the checkpoint knows, an IQN actor G(s, tau) (core/agents/quantile.IQNActor, the GAC
reproduction's network) is fitted to the task's dataset actions by the Huber quantile loss (report
Eqs. 4-5) in the checkpoint's own normalised spaces. Acting then swaps only the candidates' source: M
candidates G(s, tau_m), tau_m ~ U[0, 1]^A, in one forward pass, scored by the checkpoint's critic head k
and chosen by the same SfBC rule (core/acting.choose: softmax(alpha Q), num_selected averaged). Printed,
for the diffusion sampler (the checkpoint's acting settings, the baseline) and the IQN:
- decision latency of one state (p50 / p99 / mean ms, one torch thread, states of a real episode);
- the normalised score per task (the same evaluation seeds, batched acting) and its mean.

Ours, not the report's or the paper's: the IQN is fitted on each task's REAL data, which a continual
learner no longer has for old tasks (inside CuGRO it would be fitted on the replayed pseudo samples, as
the diffusion model is); so its score here is an upper bound of what it would give as a learner option.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from cugro_ros.core.acting import select_actions  # noqa: E402
from cugro_ros.core.agents.quantile import huber_quantile_loss  # noqa: E402
from cugro_ros.core.cugro.datasets import find_task_datasets  # noqa: E402
from cugro_ros.core.cugro.one_pass import OnePassBehavior  # noqa: E402
from cugro_ros.core.cugro.policy import CuGROPolicy  # noqa: E402
from cugro_ros.core.evaluation.episodes import decision_times_ms, percentile, run_episodes  # noqa: E402
from cugro_ros.core.evaluation.metrics import normalized_score  # noqa: E402
from cugro_ros.runs.run_dir import latest_checkpoint  # noqa: E402


def fit_iqn(states: np.ndarray, actions: np.ndarray, steps: int, batch: int, hidden: tuple[int, ...],
            features: int, kappa: float, lr: float, seed: int) -> tuple[OnePassBehavior, float, float]:
    """G(s, tau) fitted to normalised (state, action) pairs: Huber quantile regression, tau ~ U per sample
    (the loss averaged over every element, as in the figures committed; the learner option sums over the
    action dimensions)."""
    torch.manual_seed(seed)
    s = torch.as_tensor(states, dtype=torch.float32)
    a = torch.as_tensor(np.clip(actions, -1.0, 1.0), dtype=torch.float32)
    model = OnePassBehavior(s.shape[1], a.shape[1], hidden, features, kappa=kappa)
    actor = model.actor
    opt = torch.optim.Adam(actor.parameters(), lr=lr)
    g = torch.Generator().manual_seed(seed)
    t0, window = time.perf_counter(), []
    for _ in range(steps):
        idx = torch.randint(0, len(s), (batch,), generator=g)
        tau = torch.rand(batch, a.shape[1], generator=g)
        loss = huber_quantile_loss(a[idx], actor(s[idx], tau), tau, kappa).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        window = (window + [float(loss.detach())])[-100:]
    return model.eval(), statistics.fmean(window), time.perf_counter() - t0


class IQNActing:
    """`act_batch` / `act` as CuGROPolicy has them, with the candidates drawn from per-task one-pass models
    (core.acting.select_actions, the learner's own SfBC selection, given the model instead of the ODE)."""

    def __init__(self, policy: CuGROPolicy, models: dict[int, OnePassBehavior], seed: int = 0):
        self.policy, self.models = policy, models
        self.learner = policy.learner
        self.generator = torch.Generator().manual_seed(seed)

    def reseed(self, seed: int, task: int = 0) -> None:
        self.generator.manual_seed(int(seed) + 7919 * int(task))

    @torch.no_grad()
    def act_batch(self, obs: np.ndarray, task_index: int, deterministic: bool = False) -> np.ndarray:
        learner, acting = self.learner, self.policy.acting
        frame, k = learner.frame, int(task_index)
        s = torch.as_tensor(frame.state_norm(k).normalize(np.asarray(obs, dtype=np.float64)), dtype=torch.float32)
        chosen = select_actions(self.models[k], lambda st, ac: learner.critic(st, ac, k), s, acting.num_candidates,
                                acting.alpha, acting.num_selected, deterministic, generator=self.generator)
        raw = frame.action_norm(k).denormalize(chosen.numpy().astype(np.float64))
        rec = learner.records[k]
        return np.clip(raw, rec.action_low, rec.action_high)

    def act(self, obs: np.ndarray, task_index: int) -> np.ndarray:
        return self.act_batch(np.asarray(obs, dtype=np.float64)[None], task_index)[0]


def scores(policy_like, policy: CuGROPolicy, episodes: int, seed: int) -> list[float | None]:
    out = []
    for k in range(policy.num_tasks):
        info = policy.task_info(k)
        policy_like.reseed(seed, k)
        rets = run_episodes(policy_like, info["spec"], k, episodes, seed)
        out.append(normalized_score(float(np.mean(rets)), info["random_return"], info["behavior_return"]))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", help="a task_NN/ checkpoint or a run directory (its newest)")
    p.add_argument("--datasets", required=True, help="the directory of the tasks' dataset files")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--eval-seed", type=int, default=20000)
    p.add_argument("--decisions", type=int, default=300)
    p.add_argument("--steps", type=int, default=4000, help="IQN gradient steps per task")
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--hidden", default="256,256")
    p.add_argument("--features", type=int, default=64)
    p.add_argument("--kappa", type=float, default=0.1)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--out", default=None, help="write the figures as JSON here")
    args = p.parse_args()
    torch.set_num_threads(1)
    path = latest_checkpoint(args.checkpoint)
    policy = CuGROPolicy.from_checkpoint(path)
    learner, acting = policy.learner, policy.acting
    family = policy.tasks[0].family
    found = find_task_datasets(args.datasets, family, policy.num_tasks)
    print(f"checkpoint {path}: {policy.num_tasks} task(s), M={acting.num_candidates}, alpha {acting.alpha}, "
          f"{acting.num_selected} selected; diffusion {acting.solver}:{acting.steps}; 1 thread", flush=True)
    actors, fits = {}, []
    hidden = tuple(int(h) for h in args.hidden.split(","))
    for k, (file, ds) in enumerate(found):
        if ds.spec.to_dict() != policy.tasks[k].to_dict():
            raise SystemExit(f"{file}: task {ds.spec.describe()} is not the checkpoint's task {k}")
        s = learner.frame.state_norm(k).normalize(ds.obs)
        a = learner.frame.action_norm(k).normalize(ds.actions)
        actors[k], loss, secs = fit_iqn(s, a, args.steps, args.batch, hidden, args.features, args.kappa, args.lr,
                                        seed=k)
        fits.append({"task": k, "loss": loss, "seconds": round(secs, 1), "transitions": len(ds)})
        print(f"IQN task {k}: {args.steps} steps in {secs:.1f} s, final quantile loss {loss:.4f}", flush=True)
    iqn = IQNActing(policy, actors)
    last = policy.num_tasks - 1
    rows = {}
    for name, act, scorer in [("diffusion", policy.act, policy), ("iqn", iqn.act, iqn)]:
        ms = decision_times_ms(act, policy.tasks[last], last, args.decisions)
        t0 = time.perf_counter()
        sc = scores(scorer, policy, args.episodes, args.eval_seed)
        rows[name] = {"p50_ms": percentile(ms, 50), "p99_ms": percentile(ms, 99), "mean_ms": statistics.fmean(ms),
                      "scores": sc, "mean_score": float(np.mean([x for x in sc if x is not None])),
                      "eval_seconds": round(time.perf_counter() - t0, 1)}
        r = rows[name]
        print(f"{name:>10}: p50 {r['p50_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms, mean {r['mean_ms']:.2f} ms; "
              f"scores {' '.join(f'{x:.3f}' for x in sc)}, mean {r['mean_score']:.3f} ({r['eval_seconds']} s)",
              flush=True)
    d, i = rows["diffusion"], rows["iqn"]
    print(f"iqn/diffusion p50 latency {i['p50_ms'] / d['p50_ms']:.2f}x; mean score {i['mean_score']:.3f} vs "
          f"{d['mean_score']:.3f} ({i['mean_score'] - d['mean_score']:+.3f}); {args.episodes} episodes per task, "
          f"seed {args.eval_seed}")
    if args.out:
        out = pathlib.Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({"checkpoint": str(path), "args": vars(args), "fits": fits, "results": rows},
                                  indent=1))
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
