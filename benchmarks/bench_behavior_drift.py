"""Where does a behavior model drift from its predecessor on an old task: on the replayed states or off them?

    python benchmarks/bench_behavior_drift.py RUN/cugro/task_01 RUN/cugro/task_02 --task 1 \
        --datasets runs/quality/halfcheetah_vel/collect_0/datasets

OLD is the checkpoint of task K-1, NEW the one of task K, trained on the pseudo pairs OLD replayed for
task J (`--task`). On two sets of task-J states:

- pseudo: states drawn from OLD's state model p(s | J) (the replay solver and steps of OLD's config),
  the kind of state NEW's behavior model was trained on for task J;
- real: states of task J's dataset (the states an episode of task J visits are closer to these);

it compares the mean action of `--candidates` draws of NEW's mu(a | s[, J]) with OLD's (raw action
units, RMS over states and action dimensions), beside OLD against itself with other noise (the
floor that finite candidates leave). NEW close to OLD on the pseudo states and far on the real ones
says replay lost task J where the state model does not cover it; far on both says the behavior model
did not keep what it was shown. One torch thread; seeded.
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


def mean_actions(learner: CuGROLearner, raw_states: np.ndarray, task: int, candidates: int,
                 generator: torch.Generator) -> np.ndarray:
    """Mean over `candidates` draws of the learner's behavior model, in raw action units, one per state."""
    s = torch.as_tensor(learner.frame.state_norm(task).normalize(raw_states), dtype=torch.float32)
    cfg = learner.config.acting
    task_ids = task if learner.behavior.task_conditioned else None
    with torch.no_grad():
        a = learner.behavior.sample(s, steps=cfg.steps, solver=cfg.solver, generator=generator,
                                    num_per_state=candidates, task_ids=task_ids)
    a = a.reshape(len(s), candidates, -1).mean(dim=1).double().numpy()
    return learner.frame.action_norm(task).denormalize(a)


def rms(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.sqrt(np.mean((x - y) ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=pathlib.Path, help="the complete checkpoint of task K-1")
    ap.add_argument("new", type=pathlib.Path, help="the complete checkpoint of task K (same run)")
    ap.add_argument("--task", type=int, required=True, help="the old task J < K to compare on")
    ap.add_argument("--datasets", type=pathlib.Path, required=True, help="the dataset files of the run's tasks")
    ap.add_argument("--states", type=int, default=1000, help="states per set")
    ap.add_argument("--candidates", type=int, default=32, help="behavior draws averaged per state")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    old, _ = CuGROLearner.from_checkpoint(args.old)
    new, _ = CuGROLearner.from_checkpoint(args.new, load_state_model=False)
    k = args.task
    if not 0 <= k < old.critic.num_heads or new.critic.num_heads <= old.critic.num_heads:
        raise SystemExit(f"{args.old} must know task {k} and {args.new} must be a later task's checkpoint")
    if old.records[k].spec.to_dict() != new.records[k].spec.to_dict():
        raise SystemExit(f"{args.new}: task {k} is {new.records[k].spec}, not {old.records[k].spec} as in {args.old}")
    if old.state_model is None or old.state_model_tasks <= k:
        raise SystemExit(f"{args.old}: its state model does not know task {k}")
    files = sorted(args.datasets.glob("*.mcap"))
    if len(files) <= k:
        raise SystemExit(f"{args.datasets}: no dataset file for task {k}")
    data = read_dataset(files[k])
    if data.spec.to_dict() != old.records[k].spec.to_dict():
        raise SystemExit(f"{files[k]}: task {data.spec} is not the checkpoint's task {k}")
    n = args.states
    rng = np.random.default_rng(args.seed)
    real = data.obs[rng.choice(len(data.obs), size=min(n, len(data.obs)), replace=False)].astype(np.float64)
    g = torch.Generator().manual_seed(args.seed)
    with torch.no_grad():
        pseudo_box = sample_states(old.dist, old.state_model, k, n, old.config.replay.steps,
                                   old.config.replay.solver, g).double().numpy()
    pseudo = old.records[k].state_norm.denormalize(pseudo_box)
    print(f"task {k}: {args.old.name} -> {args.new.name}, {n} states per set, mean of {args.candidates} "
          f"draws per state (raw action units, RMS)", flush=True)
    for name, states in (("pseudo", pseudo), ("real", real)):
        a_old = mean_actions(old, states, k, args.candidates, torch.Generator().manual_seed(args.seed + 1))
        a_floor = mean_actions(old, states, k, args.candidates, torch.Generator().manual_seed(args.seed + 2))
        a_new = mean_actions(new, states, k, args.candidates, torch.Generator().manual_seed(args.seed + 3))
        print(f"  {name:6s} states: new vs old {rms(a_new, a_old):.4f}   old vs old (noise floor) "
              f"{rms(a_floor, a_old):.4f}", flush=True)


if __name__ == "__main__":
    main()
