"""The PNGs of a pump-turbine study document (runs/pump_turbine_studies.py's study.json): training curves
(mean and min-max band over seeds), episodes to threshold against the parameters or the varied value
(Figs. 19-28), AC / TRPO / PPO side by side (Figs. 31-32), each trained policy against the best PID
(Fig. 15) and the learning-rate grid (Fig. 27). matplotlib is imported only here."""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Any

import numpy as np

from cugro_ros.core.pump_turbine.plant import PlantParams
from cugro_ros.runs.pump_turbine_study_tables import learning_rate_grid


def _save(fig, path: Path) -> Path:
    """Lay out, write (110 dpi) and close a figure; its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_study(document: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cugro_ros.core.pump_turbine.training import moving_average

    paths = []
    exps = document["experiments"]
    groups: dict[str, list[str]] = {}
    for name, e in exps.items():
        if document["study"] == "matlab":    # one panel each: the experiments differ in sample time (scale)
            title = f"{name} ({e['agent']}, {e['sample_time']:g} s): {e['label']}"
        else:
            title = e["label"] if document["study"] == "hyper" else f"{e['agent']} ({e['set_up']})"
        groups.setdefault(title, []).append(name)
    cols = min(3, len(groups))
    rows = math.ceil(len(groups) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.6 * rows), squeeze=False)
    for ax, (title, names) in zip(axes.flat, groups.items(), strict=False):
        for name in names:
            curves = np.stack([moving_average(r["returns"]) for r in exps[name]["runs"]])
            x = np.arange(1, curves.shape[1] + 1)
            line, = ax.plot(x, curves.mean(0), lw=1, label=f"{name} {exps[name]['label']}".strip())
            ax.fill_between(x, curves.min(0), curves.max(0), color=line.get_color(), alpha=0.2)
        set_up = exps[names[0]]["set_up"]
        levels = exps[names[0]].get("thresholds") or document["thresholds"]["discrete" if set_up == "discrete"
                                                                             else "continuous"]
        ax.axhline(levels["95"], color="k", ls="--", lw=0.8,
                   label="95 % of the optimum" + (" (continuous PID)" if set_up == "extended" else ""))
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("episode")
        ax.set_ylabel("15-episode average return")
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(groups):]:
        ax.axis("off")
    paths.append(_save(fig, out / f"{document['study']}_curves.png"))
    if document["study"] in ("network", "hyper"):
        fig, axes = plt.subplots(1, len(groups), figsize=(4.5 * len(groups), 3.6), squeeze=False)
        for ax, (title, names) in zip(axes.flat, groups.items(), strict=True):
            for p in ("90", "95", "98", "99"):
                xs, ys = [], []
                for name in names:
                    e = exps[name]
                    value = e["summary"]["episodes_to"][p]["mean"]
                    if value is not None:
                        xs.append(e["learnable_parameters"] if document["study"] == "network" else e["axis"])
                        ys.append(value)
                ax.plot(xs, ys, "o-", ms=3, lw=1, label=f"{p} %")
            ax.set_xscale("log")
            ax.set_xlabel("learnable parameters" if document["study"] == "network" else title)
            ax.set_ylabel("episodes to threshold (mean over seeds that reached it)")
            ax.set_title(title, fontsize=9)
            ax.legend(fontsize=7)
        paths.append(_save(fig, out / f"{document['study']}_episodes_to_threshold.png"))
    if document["study"] == "matlab" and {"M6", "M8", "M9"} <= set(exps):   # Figs. 31-32 at M6's settings
        fig, ax = plt.subplots(figsize=(6.5, 3.8))
        for name in ("M9", "M8", "M6"):
            curves = np.stack([moving_average(r["returns"]) for r in exps[name]["runs"]])
            x = np.arange(1, curves.shape[1] + 1)
            for i, curve in enumerate(curves):
                ax.plot(x, curve, lw=0.8, color={"M6": "C1", "M8": "C3", "M9": "C0"}[name],
                        label=f"{exps[name]['agent'].upper()} ({name}), each seed" if i == 0 else None)
        ax.axhline(document["thresholds"]["continuous"]["95"], color="k", ls="--", lw=0.8, label="95 % of the optimum")
        ax.set_xlabel("episode")
        ax.set_ylabel("15-episode average return")
        ax.set_title("AC, TRPO and PPO at M6's settings (Figs. 31-32, NN3.5)", fontsize=9)
        ax.legend(fontsize=7)
        paths.append(_save(fig, out / f"{document['study']}_fig31_32.png"))
    for name, e in exps.items():
        if document["study"] == "matlab" and all("nominal" in r for r in e["runs"]):
            paths.append(plot_policy_vs_pid(e, out / f"{document['study']}_{name}_policy_vs_pid.png",
                                            f"{name}: {e['label']}"))
    grid = learning_rate_grid(document)
    if grid is not None:   # Fig. 27: the best average over the actor and critic learning rates
        actor, critic, best = grid
        fig, ax = plt.subplots(figsize=(5.2, 4.2))
        image = ax.imshow(best, origin="lower", cmap="viridis")
        ax.set_xticks(range(len(critic)), [f"{c:g}" for c in critic])
        ax.set_yticks(range(len(actor)), [f"{a:g}" for a in actor])
        for (i, j), value in np.ndenumerate(best):
            if np.isfinite(value):
                ax.text(j, i, f"{round(value):d}", ha="center", va="center", fontsize=7,
                        color="k" if image.norm(value) > 0.6 else "w")
        if actor == critic:
            ax.plot([0, len(actor) - 1], [0, len(actor) - 1], "r-", lw=0.8, label="equal rates")
        ax.set_xlabel("critic learning rate")
        ax.set_ylabel("actor learning rate")
        ax.set_title("best 15-episode average, mean over seeds", fontsize=9)
        fig.colorbar(image, ax=ax)
        paths.append(_save(fig, out / f"{document['study']}_lr_grid.png"))
    return paths


@functools.lru_cache(maxsize=8)   # one PID search per sample time, not one per plot
def pid_trajectory(sample_time: float = 1.0) -> tuple[tuple[float, ...], tuple[float, ...], float]:
    """(heights, air in %, return) of this plant's best PID controller (the continuous optimum) at
    `sample_time`, one deterministic episode in the env."""
    from cugro_ros.core.pump_turbine.controllers import best_pid
    from cugro_ros.core.pump_turbine.training import make_env

    env = make_env("continuous", sample_time=sample_time)
    pid = best_pid(env.params)[0]
    obs, _ = env.reset()
    heights, air, total, state = [env.params.h_init], [], 0.0, {}
    while True:
        action = pid.act(obs, state, env.params.sample_time)
        obs, reward, _, truncated, _ = env.step(action)
        heights.append(env._h)
        air.append(float(action[0]))
        total += reward
        if truncated:
            return tuple(heights), tuple(air), total


def plot_policy_vs_pid(experiment: dict[str, Any], path: Path, title: str) -> Path:
    """Fig. 15: water level h_t and air supply a_t over time, each seed's trained policy (deterministic,
    solid) against the best PID (dashed), with the blow-out and critical heights."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dt = experiment["sample_time"]
    p = PlantParams()
    pid_h, pid_a, pid_return = pid_trajectory(dt)
    fig, (ax_h, ax_a) = plt.subplots(2, 1, figsize=(7, 5.2), sharex=True)
    t_h = np.arange(len(pid_h)) * dt
    ax_h.plot(t_h, pid_h, "k--", lw=1.2, label=f"PID (return {pid_return:.1f})")
    ax_a.plot(t_h[:-1], pid_a, "k--", lw=1.2, drawstyle="steps-post", label="PID")
    for r in experiment["runs"]:
        nominal = r["nominal"]
        line, = ax_h.plot(t_h[:len(nominal["heights"])], nominal["heights"], lw=1,
                          label=f"seed {r['seed']} (return {nominal['return']:.1f})")
        ax_a.plot(t_h[:len(nominal["air"])], nominal["air"], lw=1, color=line.get_color(), drawstyle="steps-post",
                  label=f"seed {r['seed']}")
    for level, name in ((p.h_blow_out, "blow-out height"), (p.h_crit, "critical height")):
        ax_h.axhline(level, color="grey", lw=0.6, ls=":")
        ax_h.text(t_h[-1], level, name, fontsize=6, ha="right", va="bottom", color="grey")
    ax_h.set_ylabel("water level h_t [m]")
    ax_a.set_ylabel("air supply a_t [%]")
    ax_a.set_xlabel("t [s]")
    ax_h.set_title(title, fontsize=9)
    ax_h.legend(fontsize=6)
    ax_a.legend(fontsize=6)
    return _save(fig, path)
