"""Dataset file I/O: write and read throughput and bytes per transition, against the generic
readers measured in the same run.

    python benchmarks/bench_dataset_io.py                 # 1M HalfCheetah transitions (17/6)
    python benchmarks/bench_dataset_io.py -n 200000 --compressions zstd,lz4

The transitions are a real MuJoCo rollout (uniform random actions) of `--rollout` steps, tiled
to `-n` rows (seq, episode and step keep counting), so chunks compress like real data. Figures:
- write: `write_dataset` (arrays -> finished MCAP file), transitions/s;
- read:  `read_dataset` (file -> validated Dataset arrays, CRCs checked), transitions/s;
- baselines on the same file: `mcap_ros2`'s DecoderFactory with `mcap`'s reader (one Python
  message object per transition) and `rosbags`' AnyReader + deserialize, messages/s; and
  `mcap`'s `iter_messages` without decoding, for reference.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cugro_ros.core.data.dataset import Dataset  # noqa: E402
from cugro_ros.core.data.mcap_io import read_dataset, write_dataset  # noqa: E402
from cugro_ros.core.simulation import TaskSimulator  # noqa: E402
from cugro_ros.core.tasks import reference_tasks  # noqa: E402


def make_dataset(n: int, rollout: int, seed: int = 0) -> Dataset:
    spec = reference_tasks("halfcheetah_vel", 1)[0]
    sim = TaskSimulator(spec, seed=seed)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    ts = [sim.step(rng.uniform(sim.action_low, sim.action_high)) for _ in range(rollout)]
    print(f"rollout: {rollout} HalfCheetah steps in {time.perf_counter() - t0:.1f} s", flush=True)
    reps = -(-n // rollout)

    def tile(values, dtype=np.float64):
        return np.tile(np.asarray(values, dtype=dtype), (reps,) + (1,) * (np.ndim(values) - 1))[:n]

    episodes = np.array([t.episode for t in ts], dtype=np.int64)
    per_rep = episodes.max() + 1
    episode = (tile(episodes, np.int64) + np.repeat(np.arange(reps) * per_rep, rollout)[:n]).astype(np.int64)
    return Dataset(spec, tile([t.obs for t in ts]), tile([t.action for t in ts]), tile([t.reward for t in ts]),
                   tile([t.next_obs for t in ts]), tile([t.terminated for t in ts], bool),
                   tile([t.truncated for t in ts], bool), episode, tile([t.step for t in ts], np.int64),
                   behavior_return=0.0, random_return=0.0)


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def baseline_mcap_ros2(path: Path, limit: int) -> tuple[int, float]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    rows = []
    t0 = time.perf_counter()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/transition"], log_time_order=False):
            rows.append(msg.data)
            if len(rows) >= limit:
                break
    return len(rows), time.perf_counter() - t0


def baseline_rosbags(path: Path, limit: int) -> tuple[int, float]:
    from rosbags.highlevel import AnyReader

    rows = []
    t0 = time.perf_counter()
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == "/transition"]
        for conn, _, raw in reader.messages(connections=conns):
            rows.append(reader.deserialize(raw, conn.msgtype).data)
            if len(rows) >= limit:
                break
    return len(rows), time.perf_counter() - t0


def baseline_mcap_raw(path: Path, limit: int) -> tuple[int, float]:
    from mcap.reader import make_reader

    n = 0
    t0 = time.perf_counter()
    with open(path, "rb") as f:
        for _ in make_reader(f).iter_messages(topics=["/transition"], log_time_order=False):
            n += 1
            if n >= limit:
                break
    return n, time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-n", type=int, default=1_000_000, help="transitions (default 1M)")
    parser.add_argument("--rollout", type=int, default=20_000, help="real env steps, tiled to n")
    parser.add_argument("--compressions", default="zstd", help="comma-separated: zstd,lz4,none")
    parser.add_argument("--baseline-limit", type=int, default=0, help="decode at most this many messages with "
                        "each baseline (0: all)")
    parser.add_argument("--dir", default=None, help="where to write the files (default: a temp dir)")
    args = parser.parse_args()
    ds = make_dataset(args.n, min(args.rollout, args.n))
    out_dir = Path(args.dir or tempfile.mkdtemp(prefix="bench_dataset_io_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    limit = args.baseline_limit or args.n
    results = []
    for comp in args.compressions.split(","):
        path = out_dir / f"halfcheetah_{comp}.mcap"
        if path.exists():
            path.unlink()
        _, tw = timed(lambda path=path, comp=comp: write_dataset(path, ds, compression=comp))
        size = os.path.getsize(path)
        back, tr = timed(lambda path=path: read_dataset(path))
        assert len(back) == args.n and np.array_equal(back.obs[-5:], ds.obs[-5:])
        del back
        row = {"compression": comp, "write": args.n / tw, "read": args.n / tr, "bytes": size / args.n,
               "path": path}
        print(f"[{comp}] write {row['write']:,.0f} transitions/s ({tw:.2f} s), read {row['read']:,.0f} "
              f"transitions/s ({tr:.2f} s), {row['bytes']:.1f} bytes/transition", flush=True)
        results.append(row)
    path = results[0]["path"]
    baselines = {}
    for name, fn in (("mcap_ros2 DecoderFactory", baseline_mcap_ros2), ("rosbags AnyReader", baseline_rosbags),
                     ("mcap iter_messages, no decoding", baseline_mcap_raw)):
        n, t = fn(path, limit)
        baselines[name] = n / t
        print(f"[baseline] {name}: {n:,} messages in {t:.2f} s = {n / t:,.0f} messages/s", flush=True)
    ours = results[0]["read"]
    print()
    print(f"dataset I/O, {args.n:,} HalfCheetah transitions (obs 17, act 6), one process, this machine")
    print(f"{'':34s} {'transitions/s':>14s}")
    for r in results:
        label = f"write_dataset ({r['compression']})"
        print(f"{label:34s} {r['write']:14,.0f}   {r['bytes']:.1f} bytes/transition")
        print(f"{'read_dataset (' + r['compression'] + ')':34s} {r['read']:14,.0f}")
    for name, rate in baselines.items():
        print(f"{name:34s} {rate:14,.0f}   ours / this = {ours / rate:.1f}x")
    target_ok = ours >= 4 * baselines["mcap_ros2 DecoderFactory"] and ours > baselines["rosbags AnyReader"]
    print(f"target (>= 4x mcap_ros2 and faster than rosbags): {'met' if target_ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
