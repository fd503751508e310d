"""Acting samplers on a TRAINED checkpoint: normalised score and decision latency, side by side.

    python benchmarks/bench_acting_score.py runs/bench/cugro            # its last checkpoint
    python benchmarks/bench_acting_score.py CKPT --samplers dpmpp_2m:10 dpmpp_2m:15 --episodes 10
    python benchmarks/bench_acting_score.py CKPT --samplers dpmpp_2m:4 dpmpp_2m:10:16 --ref dpmpp_2m:10 --json out.json

For each sampler, `solver:steps[:candidates]` (default: the checkpoint's acting sampler; candidates
default to the checkpoint's `acting.num_candidates`), and the baseline (`--ref`, default the reference
100-step DPM-Solver-3; `--ref dpmpp_2m:10` is the `cpu` profile's own ODE path), in the same run, it prints:
- latency of one decision (1 state x M candidates through the trained behavior model, scored by the
  trained critic head: `CuGROPolicy.act`, one torch thread), p50/p99/mean over `--decisions`;
- the normalised score on every task the checkpoint knows (fixed-seed episodes, batched acting:
  `evaluate_checkpoint`), its mean, and the difference to the baseline's mean.

The untrained-network latency sweep is benchmarks/bench_acting.py (the diffusion module's).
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

from cugro_ros.core.cugro.evaluation import evaluate_checkpoint  # noqa: E402
from cugro_ros.core.cugro.policy import CuGROPolicy  # noqa: E402
from cugro_ros.core.diffusion.samplers import SOLVERS  # noqa: E402
from cugro_ros.core.evaluation.episodes import decision_times_ms, percentile  # noqa: E402
from cugro_ros.runs.trainer import latest_checkpoint  # noqa: E402


def decision_latency(path, decisions: int, task: int, **acting) -> list[float]:
    """ms per `act` on states of a real episode (the policy's own rollout, first `decisions` + 20 steps)."""
    policy = CuGROPolicy.from_checkpoint(path, seed=0, **acting)
    return decision_times_ms(policy.act, policy.tasks[task], task, decisions)


def parse_sampler(item: str, default_candidates: int) -> dict | None:
    """`solver:steps[:candidates]` as acting overrides; None when it is not one."""
    parts = item.split(":")
    if len(parts) not in (2, 3) or parts[0] not in SOLVERS or not all(x.isdigit() and int(x) > 0 for x in parts[1:]):
        return None
    return {"solver": parts[0], "steps": int(parts[1]),
            "num_candidates": int(parts[2]) if len(parts) == 3 else default_candidates}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", help="a task_NN/ checkpoint or a run directory")
    p.add_argument("--samplers", nargs="*", default=None,
                   help="solver:steps[:candidates] (default: the checkpoint's acting sampler)")
    p.add_argument("--ref", default="dpm_solver_3:100",
                   help="baseline, solver:steps[:candidates] (default dpm_solver_3:100)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per task (default: the config's)")
    p.add_argument("--seed", type=int, default=None, help="first evaluation episode seed (default: the config's)")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the rows as JSON")
    p.add_argument("--decisions", type=int, default=200)
    args = p.parse_args()
    torch.set_num_threads(1)
    path = latest_checkpoint(args.checkpoint)
    policy = CuGROPolicy.from_checkpoint(path)
    acting = policy.acting
    pairs = args.samplers or [f"{acting.solver}:{acting.steps}"]
    samplers = []
    for item in [*pairs, args.ref]:
        parsed = parse_sampler(item, acting.num_candidates)
        if parsed is None:
            p.error(f"'{item}' is not solver:steps[:candidates] with a solver in {sorted(SOLVERS)}")
        samplers.append(parsed)
    print(f"checkpoint {path}: method {policy.learner.method.name}, {policy.num_tasks} task(s), "
          f"M={acting.num_candidates} candidates, alpha {acting.alpha}, {acting.num_selected} selected; 1 thread")
    rows = []
    for sampler in samplers:
        ms = decision_latency(path, args.decisions, policy.num_tasks - 1, **sampler)
        t0 = time.perf_counter()
        ev = evaluate_checkpoint(path, args.episodes, seed=args.seed, **sampler)
        rows.append((sampler, ms, ev, time.perf_counter() - t0))
    ref_mean = float(np.mean([s for s in rows[-1][2]["scores"] if s is not None])) if rows[-1][2]["scores"] else None
    head = (f"{'solver':>13} {'steps':>5} {'M':>3} {'p50 ms':>7} {'p99 ms':>7} {'mean ms':>7} {'mean score':>10} "
            f"{'vs ref':>7} {'eval s':>7}  per-task scores")
    print(head)
    print("-" * len(head))
    out = []
    for sampler, ms, ev, secs in rows:
        scores = [s for s in ev["scores"] if s is not None]
        mean = float(np.mean(scores)) if scores else float("nan")
        diff = f"{mean - ref_mean:+7.3f}" if ref_mean is not None else "      -"
        per = " ".join(f"{s:.3f}" if s is not None else f"{r:.1f}" for s, r in zip(ev["scores"], ev["returns"],
                                                                                  strict=True))
        print(f"{sampler['solver']:>13} {sampler['steps']:>5} {sampler['num_candidates']:>3} "
              f"{percentile(ms, 50):>7.2f} {percentile(ms, 99):>7.2f} "
              f"{statistics.fmean(ms):>7.2f} {mean:>10.3f} {diff} {secs:>7.1f}  {per}", flush=True)
        out.append({**sampler, "p50_ms": percentile(ms, 50), "p99_ms": percentile(ms, 99),
                    "mean_ms": statistics.fmean(ms), "scores": ev["scores"], "mean_score": mean,
                    "episodes": ev["episodes"], "seed": ev["seed"], "baseline": sampler is samplers[-1]})
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({"checkpoint": str(path), "rows": out}, indent=1) + "\n")
    print(f"targets: p50 <= 3 ms on a 2-core AVX2 host (issue 47; issue 4's were <= 10 ms p50, <= 20 ms p99); "
          f"mean score within 0.01 of the baseline ({args.ref}); {ev['episodes']} episodes per task, seed {ev['seed']}")


if __name__ == "__main__":
    main()
