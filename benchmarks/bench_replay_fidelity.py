"""How close are a checkpoint's pseudo states to the real states of each task it can replay?

    python benchmarks/bench_replay_fidelity.py runs/bench/cpu/cugro/task_01 runs/bench/cpu/cugro/task_02 \
        --datasets runs/bench/datasets

For every task k the checkpoint's state model p(s | k) knows, draws `--samples` pseudo states
(the replay solver and steps of the checkpoint's config unless given) and compares them with the
real states of task k's dataset, all in task k's normalised box:

- real->pseudo: mean distance from a held-out real state to its nearest pseudo state (coverage;
  compare with real->real, the same distance to an equally large set of other real states);
- pseudo->real: mean distance from a pseudo state to its nearest real state (off-manifold samples);
- |d mean|: mean absolute difference of the per-dimension means; std ratio: mean of pseudo/real
  per-dimension standard deviations (below 1: the pseudo states are under-dispersed).

Passing the checkpoints of successive tasks shows how replay of an old task degrades from one
generation of state model to the next. One torch thread; seeded.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from cugro_ros.core.cugro.distributed import sample_states  # noqa: E402
from cugro_ros.core.cugro.learner import CuGROLearner  # noqa: E402
from cugro_ros.core.data.mcap_io import read_dataset  # noqa: E402


def mean_nn_distance(queries: np.ndarray, points: np.ndarray) -> float:
    return float(torch.cdist(torch.as_tensor(queries), torch.as_tensor(points)).min(dim=1).values.mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", type=pathlib.Path, nargs="+", help="complete task_NN checkpoints of a cugro run")
    ap.add_argument("--datasets", type=pathlib.Path, required=True, help="the dataset files of the run's tasks")
    ap.add_argument("--samples", type=int, default=4000, help="pseudo states per task (and real reference states)")
    ap.add_argument("--steps", type=int, help="solver steps (default: the checkpoint's replay.steps)")
    ap.add_argument("--solver", help="solver (default: the checkpoint's replay.solver)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    files = sorted(args.datasets.glob("*.mcap"))
    n = args.samples
    for path in args.checkpoints:
        learner, _ = CuGROLearner.from_checkpoint(path)
        if learner.state_model is None or learner.state_model_tasks == 0:
            raise SystemExit(f"{path}: has no trained state model (method {learner.method.name})")
        steps = args.steps or learner.config.replay.steps
        solver = args.solver or learner.config.replay.solver
        generator = torch.Generator().manual_seed(args.seed)
        for k in range(learner.state_model_tasks):
            if k >= len(files):
                raise SystemExit(f"{args.datasets}: no dataset file for task {k}")
            data = read_dataset(files[k])
            if data.spec.to_dict() != learner.records[k].spec.to_dict():
                raise SystemExit(f"{files[k]}: task {data.spec} is not the checkpoint's task {k}")
            real = learner.records[k].state_norm.normalize(data.obs).astype(np.float32)
            if len(real) < n + n // 2:
                raise SystemExit(f"{files[k]}: {len(real)} states, --samples {n} needs {n + n // 2}")
            order = np.random.default_rng(args.seed).permutation(len(real))
            reference, held_out = real[order[:n]], real[order[n:n + n // 2]]
            with torch.no_grad():
                pseudo = sample_states(learner.dist, learner.state_model, k, n, steps, solver, generator).numpy()
            print(f"{path} task {k} ({solver} x {steps}): real->pseudo {mean_nn_distance(held_out, pseudo):.3f}"
                  f"  real->real {mean_nn_distance(held_out, reference):.3f}"
                  f"  pseudo->real {mean_nn_distance(pseudo[:n // 2], reference):.3f}"
                  f"  |d mean| {np.abs(pseudo.mean(0) - real.mean(0)).mean():.3f}"
                  f"  std ratio {np.mean(pseudo.std(0) / np.maximum(real.std(0), 1e-8)):.3f}", flush=True)


if __name__ == "__main__":
    main()
