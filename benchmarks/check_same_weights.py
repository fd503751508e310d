"""Behaviour unchanged across a refactor: the same datasets, config and seed train the same weights.

    python benchmarks/check_same_weights.py --ref <git revision> [--method cugro] [--tasks 2]

Writes scripted datasets once, then runs `cugro train --config test` on them twice: in a temporary
git worktree of `--ref` and in this working tree, each in its own process and source tree. Every
tensor of every checkpoint (behavior, state, critic, per task) must be bitwise equal. The last line
is one JSON object: {"ref", "method", "tensors", "different", "same"}; exit 1 when anything differs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def train(tree: Path, datasets: list[Path], out: Path, method: str) -> None:
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "cugro_ros.cli", "train", "--config", "test", "--method", method, "--quiet",
           "--out", str(out), *map(str, datasets)]
    result = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"training in {tree} failed ({result.returncode}):\n{result.stdout[-2000:]}"
                         f"{result.stderr[-2000:]}")


def tensors(run: Path) -> dict[str, torch.Tensor]:
    out = {}
    for task in sorted(run.glob("task_[0-9][0-9]")):
        for weights in sorted(task.glob("*.pt")):
            for key, value in torch.load(weights, weights_only=True).items():
                out[f"{task.name}/{weights.stem}/{key}"] = value
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ref", required=True, help="git revision to compare the working tree with")
    parser.add_argument("--method", default="cugro")
    parser.add_argument("--tasks", type=int, default=2)
    args = parser.parse_args()

    sys.path.insert(0, str(ROOT))
    from cugro_ros.core.cugro.rollouts import scripted_dataset
    from cugro_ros.core.data import write_dataset
    from cugro_ros.core.tasks import reference_tasks

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        datasets = []
        for i, spec in enumerate(reference_tasks("halfcheetah_vel", args.tasks, horizon=40)):
            write_dataset(tmp / f"task{i}.mcap", scripted_dataset(spec, 300, seed=i))
            datasets.append(tmp / f"task{i}.mcap")
        ref_tree = tmp / "ref"
        subprocess.run(["git", "worktree", "add", "-q", "--detach", str(ref_tree), args.ref], cwd=ROOT, check=True)
        try:
            train(ref_tree, datasets, tmp / "run_ref", args.method)
            train(ROOT, datasets, tmp / "run_new", args.method)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(ref_tree)], cwd=ROOT, check=False)
        a, b = tensors(tmp / "run_ref"), tensors(tmp / "run_new")
    if not a:
        raise SystemExit("no checkpoint tensors were written")
    different = sorted(k for k in a.keys() | b.keys() if k not in a or k not in b or not torch.equal(a[k], b[k]))
    for key in different[:20]:
        print(f"differs: {key}")
    print(json.dumps({"ref": args.ref, "method": args.method, "tensors": len(a), "different": len(different),
                      "same": not different}))
    return 1 if different else 0


if __name__ == "__main__":
    sys.exit(main())
