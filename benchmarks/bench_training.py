"""CuGRO training throughput per phase: samples/s of each model, pseudo samples/s, peak memory.

    python benchmarks/bench_training.py                       # cpu profile, 2 scripted HalfCheetah-Vel tasks
    python benchmarks/bench_training.py --datasets runs/bench/datasets --tasks 3
    python benchmarks/bench_training.py --config paper --transitions 20000
    python benchmarks/bench_training.py --precision fp32,bf16 --sweep 256,1024,4096   # precision study

With two precisions (the default `fp32,bf16`) the learner runs once per precision, every phase at
that precision (config `precision.*`, core/precision.py), and the table puts each phase's fp32 and
bf16 rates side by side with their ratio. The script also measures this machine's matmul peaks
(fp32 and bf16, 4096x512 @ 512x512, one thread) and reports each rate as a fraction of the peak
(model FLOPs: 6 x parameters of the dense layers per training sample, 2 x per generation network
call), a samples/s sweep over batch sizes per model and precision (`--sweep`), and the behaviour
model at the paper's widths (512, 256, 128) at batch 4096; the last line is
`bf16/fp32 behavior samples/s at batch B: R` for that model.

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
import dataclasses
import os
import pathlib
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from cugro_ros.core.cugro.config import PrecisionConfig, load_config  # noqa: E402
from cugro_ros.core.cugro.datasets import find_task_datasets  # noqa: E402
from cugro_ros.core.cugro.learner import PHASES  # noqa: E402
from cugro_ros.core.cugro.loops import peak_memory_mb  # noqa: E402
from cugro_ros.core.cugro.rollouts import scripted_dataset  # noqa: E402
from cugro_ros.core.diffusion.models import BehaviorModel  # noqa: E402
from cugro_ros.core.precision import compute_precision, native_bf16, resolve_precision  # noqa: E402
from cugro_ros.core.progress import ProgressLog  # noqa: E402
from cugro_ros.core.tasks import reference_tasks  # noqa: E402
from cugro_ros.runs.trainer import ContinualTrainer  # noqa: E402


def bare_train_rate(model, make_batch, batch_size: int, lr: float, steps: int, precision: str = "fp32") -> float:
    """samples/s of a plain Adam loop on model.loss (the baseline)."""
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    batch = make_batch(batch_size)
    for _ in range(3):
        with compute_precision(precision, "cpu"):
            loss = model.loss(*batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    t0 = time.perf_counter()
    for _ in range(steps):
        with compute_precision(precision, "cpu"):
            loss = model.loss(*batch)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
    return steps * batch_size / (time.perf_counter() - t0)


def compile_probe(s_dim: int, a_dim: int, net: dict, batch: int, lr: float, steps: int) -> None:
    """torch.compile of the noise predictor (the issue's optional item): compile time against the time it
    saves per step, eager measured before and after in the same run."""
    eager_a = bare_train_rate(behavior_model(s_dim, a_dim, net), behavior_batch(s_dim, a_dim), batch, lr, steps)
    compiled = behavior_model(s_dim, a_dim, net)
    compiled.net = torch.compile(compiled.net)
    t0 = time.perf_counter()
    bare_train_rate(compiled, behavior_batch(s_dim, a_dim), batch, lr, 1)          # compiles (forward + backward)
    compile_s = time.perf_counter() - t0
    rate = bare_train_rate(compiled, behavior_batch(s_dim, a_dim), batch, lr, steps)
    eager_b = bare_train_rate(behavior_model(s_dim, a_dim, net), behavior_batch(s_dim, a_dim), batch, lr, steps)
    eager = (eager_a + eager_b) / 2
    saved_per_sample = 1 / eager - 1 / rate
    even = (f"breaks even after {compile_s / saved_per_sample:,.0f} samples" if saved_per_sample > 0
            else "never breaks even")
    print(f"torch.compile of the noise predictor, batch {batch}: compile {compile_s:.1f} s; eager {eager:,.0f} "
          f"samples/s ({eager_a:,.0f} before, {eager_b:,.0f} after), compiled {rate:,.0f} ({rate / eager:.2f}x): "
          f"{even}")


def bare_generation_rate(state_model, behavior, n: int, steps: int, solver: str) -> float:
    """(state, action) pairs/s of one bare pass: p(s | k) then mu(a | s), as the replay phase draws them."""
    g = torch.Generator().manual_seed(0)
    t0 = time.perf_counter()
    with torch.no_grad():
        s = state_model.sample(0, n, steps=steps, solver=solver, generator=g)
        behavior.sample(s, steps=steps, solver=solver, generator=g)
    return n / (time.perf_counter() - t0)


def matmul_peak(dtype: torch.dtype, seconds: float = 1.0) -> float:
    """GFLOP/s of a 4096x512 @ 512x512 product on one thread in `dtype`, through F.linear (the kernels
    the networks' layers use: in bf16 a bare `a @ b` took a slower path here)."""
    a, w = torch.randn(4096, 512, dtype=dtype), torch.randn(512, 512, dtype=dtype)
    for _ in range(3):
        torch.nn.functional.linear(a, w)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        torch.nn.functional.linear(a, w)
        n += 1
    return 2 * 4096 * 512 * 512 * n / (time.perf_counter() - t0) / 1e9


def dense_params(model) -> int:
    return sum(p.numel() for name, p in model.named_parameters() if p.ndim == 2)


def behavior_model(s_dim: int, a_dim: int, net: dict):
    torch.manual_seed(0)
    return BehaviorModel(s_dim, a_dim, net)


def behavior_batch(s_dim: int, a_dim: int):
    return lambda n: (torch.rand(n, s_dim) * 2 - 1, torch.rand(n, a_dim) * 2 - 1)


def run_learner(config, method: str, datasets):
    with tempfile.TemporaryDirectory() as out:
        trainer = ContinualTrainer(config, method, out, ProgressLog(enabled=False), final=True)
        start = time.perf_counter()
        paths = trainer.run(datasets)
        total = time.perf_counter() - start
        from cugro_ros.core.cugro.checkpoint import read_manifest

        return read_manifest(paths[-1])["history"], total


def phase_rates(history) -> dict[tuple[int, str], tuple[str, float | None, float | None, float]]:
    """(position, phase) -> (model, samples/s of its fit, pseudo/s, seconds)."""
    out = {}
    for h in history:
        for name in PHASES:
            st = h["phases"][name]
            fit_key = next((k for k in st if k.endswith("_fit") and st[k]["steps"]), None)
            model = fit_key[:-4] if fit_key else ("(skipped)" if st.get("skipped") else "-")
            out[(h["position"], name)] = (model, st[fit_key]["samples_per_s"] if fit_key else None,
                                          st.get("pseudo_per_s"), st["seconds"])
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="cpu", help="learner profile or YAML (default: cpu)")
    p.add_argument("--tasks", type=int, default=2, help="tasks in the sequence (>= 2 to see replay)")
    p.add_argument("--transitions", type=int, default=10_000, help="scripted transitions per task")
    p.add_argument("--datasets", default=None, help="use collected datasets from this directory instead")
    p.add_argument("--steps", type=int, default=300, help="gradient steps per diffusion model per task")
    p.add_argument("--critic-steps", type=int, default=1000, help="critic gradient steps per task")
    p.add_argument("--method", default="cugro")
    p.add_argument("--precision", default="fp32,bf16", help="precisions to run the learner at, comma-separated")
    p.add_argument("--sweep", default="256,1024,4096", help="batch sizes of the samples/s sweep ('' = none)")
    p.add_argument("--paper-batch", type=int, default=4096, help="batch of the paper-width behaviour measurement")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (config torch_threads)")
    p.add_argument("--compile", action="store_true", help="also measure torch.compile of the noise predictor "
                   "(compile time against samples/s, at the profile's behaviour batch)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    precisions = [x for x in args.precision.split(",") if x]

    peaks = {"fp32": matmul_peak(torch.float32), "bf16": matmul_peak(torch.bfloat16)}
    print(f"CPU: {torch.backends.cpu.get_cpu_capability()}, bf16 matrix units (AMX / AVX512-BF16): "
          f"{native_bf16('cpu')}; `precision: auto` resolves to {resolve_precision('auto', 'cpu')} here")
    print(f"matmul peak (4096x512 @ 512x512, F.linear, {args.threads} thread(s)): fp32 {peaks['fp32']:,.1f} GFLOP/s, "
          f"bf16 {peaks['bf16']:,.1f} GFLOP/s ({peaks['bf16'] / peaks['fp32']:.2f}x)")
    base = load_config(args.config, {"behavior.steps": args.steps, "behavior.epochs": None,
                                     "state.steps": args.steps, "state.epochs": None,
                                     "critic.steps": args.critic_steps, "critic.epochs": None,
                                     "state.train_on_final_task": True, "torch_threads": args.threads})
    t0 = time.perf_counter()
    if args.datasets:
        datasets = [d for _, d in find_task_datasets(args.datasets, "halfcheetah_vel", args.tasks)]
    else:
        datasets = [scripted_dataset(s, args.transitions, seed=i)
                    for i, s in enumerate(reference_tasks("halfcheetah_vel", args.tasks))]
    config = base
    print(f"datasets: {len(datasets)} x {[len(d) for d in datasets]} transitions "
          f"({'collected' if args.datasets else 'scripted rollouts'}, {time.perf_counter() - t0:.1f} s); "
          f"profile {config.profile}: behavior/state widths {config.behavior.net.widths}/{config.state.net.widths}, "
          f"batch {config.behavior.batch_size}/{config.state.batch_size}/{config.critic.batch_size}, "
          f"critic {config.critic.num_layers}x{config.critic.hidden_dim}, replay {config.replay.solver} x "
          f"{config.replay.steps} steps, pseudo_ratio {config.replay.pseudo_ratio}; torch {args.threads} thread(s)")

    s_dim, a_dim = datasets[0].obs_dim, datasets[0].act_dim
    # Bare loops on fresh models of the profile's size, per precision, over batch sizes.
    sweep = [int(b) for b in args.sweep.split(",") if b]
    b_model = behavior_model(s_dim, a_dim, config.behavior.net.to_net_config())
    flops_per_sample = 6 * dense_params(b_model)
    if sweep:
        print(f"behavior model at the profile's widths {config.behavior.net.widths}, bare Adam loop, samples/s:")
        for batch in sweep:
            rates = {pr: bare_train_rate(behavior_model(s_dim, a_dim, config.behavior.net.to_net_config()),
                                         behavior_batch(s_dim, a_dim), batch, config.behavior.lr,
                                         max(10, 20000 // batch), pr) for pr in precisions}
            share = {pr: rates[pr] * flops_per_sample / 1e9 / peaks[pr] for pr in rates}
            print(f"  batch {batch:>5}: " + "  ".join(f"{pr} {rates[pr]:>9,.0f} ({share[pr]:.0%} of peak)"
                                                     for pr in precisions)
                  + (f"  bf16/fp32 {rates['bf16'] / rates['fp32']:.2f}" if set(rates) == {"fp32", "bf16"} else ""))

    if args.compile:
        compile_probe(s_dim, a_dim, config.behavior.net.to_net_config(), config.behavior.batch_size,
                      config.behavior.lr, 150)

    results = {}
    for pr in precisions:
        over = {f"precision.{f.name}": pr for f in dataclasses.fields(PrecisionConfig)}
        cfg = load_config(args.config, {"behavior.steps": args.steps, "behavior.epochs": None,
                                        "state.steps": args.steps, "state.epochs": None,
                                        "critic.steps": args.critic_steps, "critic.epochs": None,
                                        "state.train_on_final_task": True, "torch_threads": args.threads, **over})
        history, total = run_learner(cfg, args.method, datasets)
        results[pr] = (phase_rates(history), total)
        print(f"learner at {pr}: {total:.1f} s")
    head = f"{'task':>4} {'phase':>9} {'model':>9} " + " ".join(
        f"{pr + ' s':>8} {pr + ' /s':>10}" for pr in precisions) + ("  ratio" if len(precisions) == 2 else "")
    print(head)
    print("-" * len(head))
    first = results[precisions[0]][0]
    for key in first:
        model = first[key][0]
        cells, rates = [], []
        for pr in precisions:
            _, fit_rate, pseudo_rate, seconds = results[pr][0][key]
            rate = fit_rate if fit_rate is not None else pseudo_rate
            rates.append(rate)
            cells.append(f"{seconds:>8.2f} {'-' if rate is None else f'{rate:,.0f}':>10}")
        ratio = (f"  {rates[1] / rates[0]:.2f}x" if len(rates) == 2 and rates[0] and rates[1] else "")
        print(f"{key[0]:>4} {key[1]:>9} {model:>9} " + " ".join(cells) + ratio)
    if len(precisions) == 2:
        a, b = (results[pr][1] for pr in precisions)
        print(f"total learner time {precisions[0]} {a:.1f} s, {precisions[1]} {b:.1f} s: {a / b:.2f}x")
    print(f"process peak RSS {peak_memory_mb(False):.0f} MiB. Rates: samples/s of the phase's model fit; "
          "pseudo pairs/s in 'replay' (p(s|k) + mu(a|s)) and 'relabel' (mu(a|s)).")

    # The paper's behaviour widths at a batch where the matrix units can work.
    paper_net = {**config.behavior.net.to_net_config(), "widths": [512, 256, 128]}
    if set(precisions) != {"fp32", "bf16"}:
        return
    rates = {pr: bare_train_rate(behavior_model(s_dim, a_dim, paper_net), behavior_batch(s_dim, a_dim),
                                 args.paper_batch, 3e-4, 15, pr) for pr in ("fp32", "bf16")}
    flops = 6 * dense_params(behavior_model(s_dim, a_dim, paper_net))
    print(f"behavior model at the paper widths (512, 256, 128), batch {args.paper_batch}: fp32 {rates['fp32']:,.0f} "
          f"samples/s ({rates['fp32'] * flops / 1e9 / peaks['fp32']:.0%} of peak), bf16 {rates['bf16']:,.0f} "
          f"({rates['bf16'] * flops / 1e9 / peaks['bf16']:.0%} of peak)")
    print(f"bf16/fp32 behavior samples/s at batch {args.paper_batch}: {rates['bf16'] / rates['fp32']:.2f}")


if __name__ == "__main__":
    main()
