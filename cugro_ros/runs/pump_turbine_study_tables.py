"""Markdown tables of a pump-turbine study document (runs/pump_turbine_studies.py's study.json): the
experiments' best averages and episodes to threshold, the `matlab` study's differences, Tables 19-20's
validation, and the learning-rate grid of Fig. 27."""

from __future__ import annotations

from typing import Any

import numpy as np


def _mean_std(s: dict[str, Any], digits: int) -> str:
    """'mean +- std' of a core.evaluation.aggregate.stats entry (std 0 for a single seed)."""
    return f"{s['mean']:.{digits}f} +- {s['std'] or 0.0:.{digits}f}"


def difference_table(document: dict[str, Any]) -> str:
    """The `matlab` study: per experiment its label, sample time, best 15-episode average per seed as a
    fraction of the way from no action to the optimum (Table 6's scale), and episodes to 90 / 95 %."""
    lines = ["| experiment | agent | what changes | sample time | best average, % of optimum, per seed | "
             "episodes to 90 % | to 95 % |", "|---|---|---|---|---|---|---|"]
    for name, e in document["experiments"].items():
        levels = e.get("thresholds") or document["thresholds"]["continuous"]
        lo, hi = _range_of(levels)
        fractions = [100.0 * (r["best_average"] - lo) / (hi - lo) for r in e["runs"]]
        s = e["summary"]

        def to(p: str, s=s) -> str:
            t = s["episodes_to"][p]
            return f"{t['mean']:.0f} ({t['reached']}/{t['of']})" if t["mean"] is not None else f"- (0/{t['of']})"

        per_seed = " / ".join(f"{f if abs(f) >= 0.5 else 0.0:.0f}" for f in fractions)
        lines.append(f"| {name} | {e['agent']} | {e['label']} | {e['sample_time']:g} s | {per_seed} | "
                     f"{to('90')} | {to('95')} |")
    return "\n".join(lines)


def _range_of(levels: dict[str, float]) -> tuple[float, float]:
    """(no-action return, optimum) back from the stored thresholds min + p (max - min) at 90 and 99 %."""
    span = (levels["99"] - levels["90"]) / 0.09
    return levels["90"] - 0.9 * span, levels["90"] - 0.9 * span + span


def learning_rate_grid(document: dict[str, Any]) -> tuple[list[float], list[float], np.ndarray] | None:
    """The PPO experiments that vary both learning rates (Table 13) as (actor rates, critic rates, best
    average mean over seeds, NaN where a cell was not run); None unless at least two of each were run."""
    cells = {(e["overrides"]["actor_lr"], e["overrides"]["critic_lr"]): e["summary"]["best_average"]["mean"]
             for e in document["experiments"].values()
             if e["agent"] == "ppo" and {"actor_lr", "critic_lr"} <= set(e["overrides"])}
    actor = sorted({a for a, _ in cells})
    critic = sorted({c for _, c in cells})
    if len(actor) < 2 or len(critic) < 2:
        return None
    best = np.full((len(actor), len(critic)), np.nan)
    for (a, c), value in cells.items():
        best[actor.index(a), critic.index(c)] = np.nan if value is None else value
    return actor, critic, best


def markdown_table(document: dict[str, Any]) -> str:
    """Per experiment: agent, network, best average (mean +- std), episodes to 95 % (mean, reached/seeds)."""
    lines = ["| experiment | agent | set-up | parameters | best 15-episode average | episodes to 95 % | to 99 % |",
             "|---|---|---|---|---|---|---|"]
    for name, e in document["experiments"].items():
        s = e["summary"]

        def to(p: str, s=s) -> str:
            t = s["episodes_to"][p]
            return f"{t['mean']:.0f} ({t['reached']}/{t['of']})" if t["mean"] is not None else f"- (0/{t['of']})"

        lines.append(f"| {name} | {e['agent']} | {e['set_up']} | {e['learnable_parameters']} | "
                     f"{_mean_std(s['best_average'], 2)} | {to('95')} | {to('99')} |")
    return "\n".join(lines)


def validation_table(document: dict[str, Any]) -> str:
    """Tables 19-20 as the thesis runs them: each experiment's trained policies on the unseen initial heights
    and guide-vane openings: return (mean +- std over seeds) and how many seeds held the level in the band."""
    rows = [(name, e) for name, e in document["experiments"].items() if "validation" in e]
    if not rows:
        return ""
    keys = list(rows[0][1]["validation"])
    lines = ["| experiment | agent | " + " | ".join(k.replace("height", "h_init").replace("opening", "g") + " m"
                                                   for k in keys) + " |", "|---|---|" + "---|" * len(keys)]
    for name, e in rows:
        cells = []
        for k in keys:
            v = e["validation"][k]
            cells.append(f"{_mean_std(v['return'], 1)} (held {v['held_band']}/{v['of']})")
        lines.append(f"| {name} | {e['agent']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
