"""CuGRO training throughput per phase: samples/s of each model, pseudo samples/s, peak memory.

    python benchmarks/bench_training.py                       # cpu profile, 2 scripted HalfCheetah-Vel tasks
    python benchmarks/bench_training.py --datasets runs/bench/datasets --tasks 3
    python benchmarks/bench_training.py --config paper --transitions 20000

Runs `cugro` (Algorithm 1, the real learner code) on a short task sequence at the chosen profile's
widths, batch sizes and sampler settings, with the gradient-step budgets cut to `--steps` per model
(throughput does not depend on how long a phase runs), and prints one line per phase: wall time,
samples/s of the model trained in it, pseudo samples generated per second, and the phase's peak
resident memory (the kernel's high-water mark, reset at each phase start).

Baselines measured in the same run, on the same networks and batch sizes: a bare PyTorch loop of
Adam steps on `model.loss` (no sampler, logging or checkpoint machinery), and one bare
`model.sample` generation pass. The learner's rates should be close to them: the gap is the cost
of the training loop's own bookkeeping.

The datasets are either real collected ones (`--datasets DIR`, files of `cugro collect`) or, by
default, MuJoCo rollouts of a noisy scripted gait (`cugro_ros.core.cugro.rollouts`): real
transitions of the real envs, no agent training needed.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from cugro_ros.core.cugro.config import load_config  # noqa: E402
from cugro_ros.core.cugro.datasets import find_task_datasets  # noqa: E402
from cugro_ros.core.cugro.learner import PHASES  # noqa: E402
from cugro_ros.core.cugro.loops import ProgressLog, peak_memory_mb  # noqa: E402
from cugro_ros.core.cugro.rollouts import scripted_dataset  # noqa: E402
from cugro_ros.core.cugro.trainer import ContinualTrainer  # noqa: E402
from cugro_ros.core.diffusion.models import BehaviorModel, StateModel  # noqa: E402
from cugro_ros.core.tasks import reference_tasks  # noqa: E402


def bare_train_rate(model, make_batch, batch_size: int, lr: float, steps: int) -> float:
    """samples/s of a plain Adam loop on model.loss (the baseline)."""
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    batch = make_batch(batch_size)
    for _ in range(3):
        loss = model.loss(*batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    t0 = time.perf_counter()
    for _ in range(steps):
        loss = model.loss(*batch)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
    return steps * batch_size / (time.perf_counter() - t0)


def bare_generation_rate(state_model, behavior, n: int, steps: int, solver: str) -> float:
    """(state, action) pairs/s of one bare pass: p(s | k) then mu(a | s), as the replay phase draws them."""
    g = torch.Generator().manual_seed(0)
    t0 = time.perf_counter()
    with torch.no_grad():
        s = state_model.sample(0, n, steps=steps, solver=solver, generator=g)
        behavior.sample(s, steps=steps, solver=solver, generator=g)
    return n / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="cpu", help="learner profile or YAML (default: cpu)")
    p.add_argument("--tasks", type=int, default=2, help="tasks in the sequence (>= 2 to see replay)")
    p.add_argument("--transitions", type=int, default=10_000, help="scripted transitions per task")
    p.add_argument("--datasets", default=None, help="use collected datasets from this directory instead")
    p.add_argument("--steps", type=int, default=300, help="gradient steps per diffusion model per task")
    p.add_argument("--critic-steps", type=int, default=1000, help="critic gradient steps per task")
    p.add_argument("--method", default="cugro")
    args = p.parse_args()
    torch.set_num_threads(1)

    config = load_config(args.config, {"behavior.steps": args.steps, "behavior.epochs": None,
                                       "state.steps": args.steps, "state.epochs": None,
                                       "critic.steps": args.critic_steps, "critic.epochs": None,
                                       "state.train_on_final_task": True, "torch_threads": 1})
    t0 = time.perf_counter()
    if args.datasets:
        datasets = [d for _, d in find_task_datasets(args.datasets, "halfcheetah_vel", args.tasks)]
    else:
        datasets = [scripted_dataset(s, args.transitions, seed=i)
                    for i, s in enumerate(reference_tasks("halfcheetah_vel", args.tasks))]
    print(f"datasets: {len(datasets)} x {[len(d) for d in datasets]} transitions "
          f"({'collected' if args.datasets else 'scripted rollouts'}, {time.perf_counter() - t0:.1f} s); "
          f"profile {config.profile}: behavior/state widths {config.behavior.net.widths}/{config.state.net.widths}, "
          f"batch {config.behavior.batch_size}/{config.state.batch_size}/{config.critic.batch_size}, "
          f"critic {config.critic.num_layers}x{config.critic.hidden_dim}, replay {config.replay.solver} x "
          f"{config.replay.steps} steps, pseudo_ratio {config.replay.pseudo_ratio}; torch 1 thread")

    # Baselines: bare loops on fresh models of the same size.
    s_dim, a_dim = datasets[0].obs_dim, datasets[0].act_dim
    torch.manual_seed(0)
    behavior = BehaviorModel(s_dim, a_dim, config.behavior.net.to_net_config())
    state = StateModel(s_dim, config.max_tasks, config.state.net.to_net_config())
    base_b = bare_train_rate(behavior, lambda n: (torch.rand(n, s_dim) * 2 - 1, torch.rand(n, a_dim) * 2 - 1),
                             config.behavior.batch_size, config.behavior.lr, 50)
    base_s = bare_train_rate(state, lambda n: (torch.rand(n, s_dim) * 2 - 1, torch.zeros(n, dtype=torch.long)),
                             config.state.batch_size, config.state.lr, 50)
    base_g = bare_generation_rate(state, behavior, min(config.replay.batch_size, 4096), config.replay.steps,
                                  config.replay.solver)
    print(f"baseline (bare torch loop): behavior {base_b:,.0f} samples/s, state {base_s:,.0f} samples/s, "
          f"generation {base_g:,.0f} pseudo pairs/s")

    with tempfile.TemporaryDirectory() as out:
        trainer = ContinualTrainer(config, args.method, out, ProgressLog(enabled=False), final=True)
        start = time.perf_counter()
        paths = trainer.run(datasets)
        total = time.perf_counter() - start
        from cugro_ros.core.cugro.checkpoint import read_manifest

        history = read_manifest(paths[-1])["history"]
    head = (f"{'task':>4} {'phase':>9} {'seconds':>8} {'model':>9} {'steps':>6} {'samples/s':>10} {'vs bare':>8} "
            f"{'pseudo/s':>9} {'peak MiB':>9}")
    print(head)
    print("-" * len(head))
    baseline = {"behavior": base_b, "state": base_s}
    for h in history:
        for name in PHASES:
            st = h["phases"][name]
            fit_key = next((k for k in st if k.endswith("_fit")), None)
            model, steps, rate, rel = "-", "-", "-", "-"
            if fit_key and st[fit_key]["steps"]:
                model = fit_key[:-4]
                steps = st[fit_key]["steps"]
                rate = f"{st[fit_key]['samples_per_s']:,.0f}"
                if model in baseline:
                    rel = f"{st[fit_key]['samples_per_s'] / baseline[model]:.2f}x"
            pseudo = f"{st['pseudo_per_s']:,.0f}" if st.get("pseudo_per_s") else "-"
            if st.get("skipped"):
                model = "(skipped)"
            print(f"{h['position']:>4} {name:>9} {st['seconds']:>8.2f} {model:>9} {steps!s:>6} {rate:>10} {rel:>8} "
                  f"{pseudo:>9} {st['peak_rss_mb']:>9.0f}")
    print(f"total {total:.1f} s; process peak RSS {peak_memory_mb(False):.0f} MiB. Pseudo/s in 'replay' is "
          "p(s|k) + mu(a|s) pairs; in 'relabel' mu(a|s) only. 'vs bare': the learner's rate over the bare loop's.")


if __name__ == "__main__":
    main()
