"""Data-parallel training throughput: 1 process vs N torchrun ranks (gloo, CPU) at the same global batch.

    python benchmarks/bench_distributed.py                         # cpu profile nets, global batch 512, 2 ranks
    python benchmarks/bench_distributed.py --batch 1024 --steps 100 --ranks 2

Runs the real `cugro train` twice on the same two scripted HalfCheetah-Vel datasets (MCAP files):
once as a plain process (the baseline, measured in the same run) and once under
`python -m torch.distributed.run --nproc_per_node N` on loopback, each rank with one torch thread,
with `distributed.batch_mode: global`, so both runs take gradient steps on the same global batches.
The gradient-step budgets are cut to `--steps` per model (throughput does not depend on a phase's
length). From each run's checkpoint manifest it prints, side by side, every phase's training
samples/s (rows of the global batch per second, all ranks together) and pseudo samples/s, the wall
time of the whole command (process start-up, rendezvous and MCAP reading included) and, as a check
that the two runs learned the same thing, the largest weight difference between their final
checkpoints.

On this 2-core machine, shared with other work, expect little gain: two 1-thread ranks can at best
use both cores, and every step all-reduces the gradients over gloo. The figure shows that the path
works and what it costs; the gain comes with GPUs (nccl) or machines with cores to spare.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import socket
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import torch  # noqa: E402

from cugro_ros.core.cugro.checkpoint import read_manifest, read_weights  # noqa: E402
from cugro_ros.core.cugro.learner import PHASES  # noqa: E402
from cugro_ros.core.cugro.rollouts import scripted_dataset  # noqa: E402
from cugro_ros.core.data import write_dataset  # noqa: E402
from cugro_ros.core.tasks import reference_tasks  # noqa: E402


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_train(ranks: int, files: list[str], out: pathlib.Path, sets: list[str]) -> float:
    """`cugro train` as one plain process (ranks == 1) or under torchrun; its wall time."""
    env = dict(os.environ, OMP_NUM_THREADS="1", GLOO_SOCKET_IFNAME="lo",
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    train = ["-m", "cugro_ros.cli", "train", *files, "--out", str(out), "--quiet", *sets]
    if ranks == 1:
        cmd = [sys.executable, *train]
    else:
        cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", str(ranks),
               "--rdzv-backend", "c10d", "--rdzv-endpoint", f"127.0.0.1:{free_port()}", "--local-addr", "127.0.0.1",
               *train]
    start = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-4000:]}")
    return seconds


def phase_rates(run: pathlib.Path) -> dict[str, float | None]:
    """{'task 0 behavior': samples/s, 'task 1 replay': pseudo samples/s, ...} from the final manifest."""
    rates: dict[str, float | None] = {}
    for entry in read_manifest(run / "task_01")["history"]:
        for phase in PHASES:
            stats = entry["phases"][phase]
            key = f"task {entry['position']} {phase}"
            fit = stats.get(f"{phase}_fit")
            if fit and fit["steps"]:
                rates[key + " (samples/s)"] = fit["samples_per_s"]
            elif stats.get("pseudo_samples"):
                rates[key + " (pseudo/s)"] = stats["pseudo_per_s"]
    return rates


def max_weight_diff(a: pathlib.Path, b: pathlib.Path) -> float:
    ma, mb = read_manifest(a), read_manifest(b)
    diff = 0.0
    for name in ("behavior", "state", "critic"):
        wa, wb = read_weights(a, ma, name), read_weights(b, mb, name)
        diff = max(diff, max(float((wa[k] - wb[k]).abs().max()) for k in wa))
    return diff


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="cpu", help="learner profile (nets, sampler); default cpu")
    parser.add_argument("--ranks", type=int, default=2, help="torchrun ranks (default 2)")
    parser.add_argument("--batch", type=int, default=512, help="global batch of every model (default 512)")
    parser.add_argument("--steps", type=int, default=60, help="gradient steps per generative model (critic: 2x)")
    parser.add_argument("--transitions", type=int, default=2000, help="transitions per task dataset")
    parser.add_argument("--replay-steps", type=int, default=25, help="sampler steps of pseudo-data generation")
    args = parser.parse_args()
    if args.batch % args.ranks:
        parser.error(f"--batch {args.batch} must be divisible by --ranks {args.ranks}")
    torch.set_num_threads(1)

    with tempfile.TemporaryDirectory(prefix="bench_distributed_") as tmp:
        root = pathlib.Path(tmp)
        files = []
        for i, spec in enumerate(reference_tasks("halfcheetah_vel", 2)):
            files.append(str(write_dataset(root / f"task{i}.mcap", scripted_dataset(spec, args.transitions, seed=i))))
        sets = ["--config", args.config]
        for key, value in (("behavior.steps", args.steps), ("state.steps", args.steps),
                           ("behavior.epochs", "null"), ("state.epochs", "null"), ("critic.epochs", "null"),
                           ("critic.steps", 2 * args.steps), ("behavior.batch_size", args.batch),
                           ("state.batch_size", args.batch), ("critic.batch_size", args.batch),
                           ("replay.steps", args.replay_steps), ("state.train_on_final_task", "true"),
                           ("distributed.batch_mode", "global")):
            sets += ["--set", f"{key}={value}"]
        print(f"bench_distributed: config {args.config}, global batch {args.batch} ({args.batch // args.ranks} per "
              f"rank on {args.ranks} ranks), {args.steps} steps per generative model, {2 * args.steps} critic steps, "
              f"2 tasks x {args.transitions} transitions, {os.cpu_count()} CPU cores, torch {torch.__version__}")
        runs = {}
        for ranks in (1, args.ranks):
            out = root / f"run_{ranks}"
            seconds = run_train(ranks, files, out, sets)
            runs[ranks] = (seconds, phase_rates(out), out)
            print(f"  {'1 process' if ranks == 1 else f'{ranks} ranks (gloo)'}: {seconds:.1f} s wall", flush=True)

        (t1, r1, out1), (tn, rn, outn) = runs[1], runs[args.ranks]
        head = f"{'phase':34s} {'1 process':>12s} {f'{args.ranks} ranks':>12s} {'ratio':>7s}"
        print(head)
        print("-" * len(head))
        for key in r1:
            a, b = r1[key], rn.get(key)
            ratio = f"{b / a:6.2f}x" if a and b else "    -"
            print(f"{key:34s} {a or 0:12,.0f} {b or 0:12,.0f} {ratio:>7s}")
        print(f"{'whole command (s, wall)':34s} {t1:12.1f} {tn:12.1f} {t1 / tn:6.2f}x")
        print(json.dumps({"max_weight_diff_task_01": max_weight_diff(out1 / "task_01", outn / "task_01")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
