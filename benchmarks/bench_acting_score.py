"""Acting samplers on a TRAINED checkpoint: normalised score and decision latency, side by side.

    python benchmarks/bench_acting_score.py runs/bench/cugro            # its last checkpoint
    python benchmarks/bench_acting_score.py CKPT --samplers dpmpp_2m:10 dpmpp_2m:15 --episodes 10

For each sampler (default: the checkpoint's acting sampler, and the reference 100-step DPM-Solver-3
as the baseline, in the same run) it prints:
- latency of one decision (1 state x M candidates through the trained behavior model, scored by the
  trained critic head: `CuGROPolicy.act`, one torch thread), p50/p99/mean over `--decisions`;
- the normalised score on every task the checkpoint knows (fixed-seed episodes, batched acting:
  `evaluate_checkpoint`), its mean, and the difference to the baseline's mean.

The untrained-network latency sweep is benchmarks/bench_acting.py (the diffusion module's).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from cugro_ros.core.cugro.evaluation import evaluate_checkpoint  # noqa: E402
from cugro_ros.core.cugro.policy import CuGROPolicy  # noqa: E402
from cugro_ros.core.diffusion.samplers import SOLVERS  # noqa: E402
from cugro_ros.core.evaluation.episodes import decision_times_ms, percentile  # noqa: E402
from cugro_ros.runs.trainer import latest_checkpoint  # noqa: E402


def decision_latency(path, solver: str, steps: int, decisions: int, task: int) -> list[float]:
    """ms per `act` on states of a real episode (the policy's own rollout, first `decisions` + 20 steps)."""
    policy = CuGROPolicy.from_checkpoint(path, seed=0, solver=solver, steps=steps)
    return decision_times_ms(policy.act, policy.tasks[task], task, decisions)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", help="a task_NN/ checkpoint or a run directory")
    p.add_argument("--samplers", nargs="*", default=None,
                   help="solver:steps pairs (default: the checkpoint's acting sampler)")
    p.add_argument("--ref", default="dpm_solver_3:100", help="baseline sampler (default dpm_solver_3:100)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per task (default: the config's)")
    p.add_argument("--decisions", type=int, default=200)
    args = p.parse_args()
    torch.set_num_threads(1)
    path = latest_checkpoint(args.checkpoint)
    policy = CuGROPolicy.from_checkpoint(path)
    acting = policy.acting
    pairs = args.samplers or [f"{acting.solver}:{acting.steps}"]
    samplers = []
    for item in [*pairs, args.ref]:
        name, _, steps = item.partition(":")
        if name not in SOLVERS or not steps.isdigit():
            p.error(f"'{item}' is not solver:steps with a solver in {sorted(SOLVERS)}")
        samplers.append((name, int(steps)))
    print(f"checkpoint {path}: method {policy.learner.method.name}, {policy.num_tasks} task(s), "
          f"M={acting.num_candidates} candidates, alpha {acting.alpha}, {acting.num_selected} selected; 1 thread")
    rows = []
    for solver, steps in samplers:
        ms = decision_latency(path, solver, steps, args.decisions, policy.num_tasks - 1)
        t0 = time.perf_counter()
        ev = evaluate_checkpoint(path, args.episodes, solver=solver, steps=steps)
        rows.append((solver, steps, ms, ev, time.perf_counter() - t0))
    ref_mean = float(np.mean([s for s in rows[-1][3]["scores"] if s is not None])) if rows[-1][3]["scores"] else None
    head = (f"{'solver':>13} {'steps':>5} {'p50 ms':>7} {'p99 ms':>7} {'mean ms':>7} {'mean score':>10} "
            f"{'vs ref':>7} {'eval s':>7}  per-task scores")
    print(head)
    print("-" * len(head))
    for solver, steps, ms, ev, secs in rows:
        scores = [s for s in ev["scores"] if s is not None]
        mean = float(np.mean(scores)) if scores else float("nan")
        diff = f"{mean - ref_mean:+7.3f}" if ref_mean is not None else "      -"
        per = " ".join(f"{s:.3f}" if s is not None else f"{r:.1f}" for s, r in zip(ev["scores"], ev["returns"],
                                                                                  strict=True))
        print(f"{solver:>13} {steps:>5} {percentile(ms, 50):>7.2f} {percentile(ms, 99):>7.2f} "
              f"{statistics.fmean(ms):>7.2f} {mean:>10.3f} {diff} {secs:>7.1f}  {per}", flush=True)
    print(f"targets (issue 4): p50 <= 10 ms, p99 <= 20 ms; mean score within 0.02 of the baseline "
          f"({args.ref}); {ev['episodes']} episodes per task, seed {ev['seed']}")


if __name__ == "__main__":
    main()
