"""How well a family's observation tells its tasks apart: a task classifier on the offline datasets.

    python benchmarks/bench_task_identifiability.py runs/quality/swimmer_dir/collect_0/datasets \
        --family swimmer_dir --tasks 3

The paper's behavior model mu(a | s) has to infer the task from the state; ours, mu(a | s, k), is
told it (docs/learner.md, "Task-conditioned behavior model"). Where the state identifies the task,
the two models see the same information and should score alike; where the tasks' states overlap, one
mu(a | s) of the union averages actions that disagree. This trains an MLP classifier p(k | s) (and
p(k | s, a) for reference) on 80% of the tasks' real rows and prints its held-out accuracy per task,
beside chance. Each task's observations are standardised with the union's statistics, as the
`global` policy frame does. One torch thread; about 90 s per family here.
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
from torch import nn  # noqa: E402

from cugro_ros.core.cugro.datasets import find_task_datasets  # noqa: E402


def held_out_accuracy(x: np.ndarray, y: np.ndarray, late: np.ndarray, num_tasks: int, steps: int,
                      seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-task accuracy of an MLP p(k | x) on a held-out 20% of the rows, and on those of them that
    are `late` (the last quarter of each task's collection, where its behavior agent is best)."""
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(x))
    split = int(0.8 * len(x))
    train, test = order[:split], order[split:]
    mean, std = x[train].mean(0), x[train].std(0) + 1e-6
    xt = torch.as_tensor((x - mean) / std, dtype=torch.float32)
    yt = torch.as_tensor(y)
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(x.shape[1], 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(),
                        nn.Linear(256, num_tasks))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(seed)
    train_t = torch.as_tensor(train)
    for _ in range(steps):
        idx = train_t[torch.randint(0, len(train_t), (256,), generator=g)]
        loss = nn.functional.cross_entropy(net(xt[idx]), yt[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        predicted = net(xt[test]).argmax(-1).numpy()
    truth, late_test = y[test], late[test]
    return (np.array([(predicted[truth == k] == k).mean() for k in range(num_tasks)]),
            np.array([(predicted[(truth == k) & late_test] == k).mean() for k in range(num_tasks)]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", type=pathlib.Path)
    parser.add_argument("--family", required=True)
    parser.add_argument("--tasks", type=int, required=True)
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    found = find_task_datasets(args.datasets, args.family, args.tasks)
    states = np.concatenate([d.obs for _, d in found])
    actions = np.concatenate([d.actions for _, d in found])
    labels = np.concatenate([np.full(len(d), k, dtype=np.int64) for k, (_, d) in enumerate(found)])
    # rows are in collection order: the first ones are the warm-up's uniform actions, alike for every task
    late = np.concatenate([np.arange(len(d)) >= 0.75 * len(d) for _, d in found])
    tasks = " / ".join(str(d.spec.params) for _, d in found)
    print(f"{args.family}: {args.tasks} tasks ({tasks}), {len(states)} rows, chance {1 / args.tasks:.3f}")
    for name, x in (("p(k | s)", states), ("p(k | s, a)", np.concatenate([states, actions], 1))):
        acc, acc_late = held_out_accuracy(x.astype(np.float32), labels, late, args.tasks, args.steps, args.seed)
        print(f"  {name:12s} held-out accuracy {acc.mean():.3f} (per task {' / '.join(f'{a:.3f}' for a in acc)}); "
              f"last quarter of each collection {acc_late.mean():.3f} "
              f"({' / '.join(f'{a:.3f}' for a in acc_late)})", flush=True)


if __name__ == "__main__":
    main()
