"""Results over several seeds: per-metric mean, standard deviation and 95% interval; the summary file.

A multi-seed benchmark has one results document (docs/results-schema.md) per run, a run being one
(collection seed, learner seed) pair. `aggregate` reduces them to one document:

    stats(x_1..x_n) = mean, sample std (ddof 1), 95% interval mean +- t_{0.975, n-1} std / sqrt(n)
    margin(A, B)    = stats of the per-run differences A_r - B_r (paired: same datasets, same seed)
    gap closed      = (mean A - mean F) / (mean O - mean F)            A = cugro, F = finetune, O = oracle
    ratio to oracle = mean A / mean O

With one run the std and the interval are None (no spread can be measured from one value).
`summary_entry` is one family's entry of docs/results/summary.json; `format_summary_table` the
Markdown table the README shows (the entries of the `cpu` profile as shipped, `as_shipped`) and
docs/experiments/quality.md shows (every entry), generated from that file.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cugro_ros.core.evaluation.metrics import continual_metrics

AGGREGATE_FORMAT = "cugro-aggregate"
AGGREGATE_VERSION = 1
SUMMARY_METRICS = ("final_average", "mean_forgetting", "backward_transfer", "learned_average")
REFERENCES = ("finetune", "oracle", "multitask")   # the bounds the replay methods are compared with

# t_{0.975, df} for df = 1..30 (scipy.stats.t.ppf, 6 decimals); beyond, the Cornish-Fisher expansion
# (error < 1e-4 at df 31). No scipy dependency for one quantile.
_T975 = (12.706205, 4.302653, 3.182446, 2.776445, 2.570582, 2.446912, 2.364624, 2.306004, 2.262157, 2.228139,
         2.200985, 2.178813, 2.160369, 2.144787, 2.13145, 2.119905, 2.109816, 2.100922, 2.093024, 2.085963,
         2.079614, 2.073873, 2.068658, 2.063899, 2.059539, 2.055529, 2.051831, 2.048407, 2.04523, 2.042272)


def t975(df: int) -> float:
    """The 97.5% quantile of Student's t with `df` degrees of freedom (df >= 1)."""
    if df < 1:
        raise ValueError(f"t975 needs df >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959963984540054
    return z + (z ** 3 + z) / (4 * df) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * df * df)


def stats(values: Sequence[float | None]) -> dict[str, Any]:
    """mean, std, 95% interval and n of the measured values (None entries are left out and counted)."""
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    n = len(vals)
    out: dict[str, Any] = {"values": [None if v is None else float(v) for v in values], "n": n,
                           "missing": len(values) - n, "mean": None, "std": None, "ci95": None}
    if n == 0:
        return out
    mean = float(np.mean(vals))
    out["mean"] = mean
    if n >= 2:
        std = float(np.std(vals, ddof=1))
        half = t975(n - 1) * std / math.sqrt(n)
        out["std"], out["ci95"] = std, [mean - half, mean + half]
    return out


def _matrix_stats(matrices: Sequence[Sequence[Sequence[float | None]]]) -> tuple[list, list]:
    """Element-wise mean and std (None where no run measured the cell)."""
    k = len(matrices[0])
    mean = [[None] * k for _ in range(k)]
    std = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(k):
            s = stats([m[i][j] for m in matrices])
            mean[i][j], std[i][j] = s["mean"], s["std"]
    return mean, std


def aggregate(runs: Mapping[str, Mapping[str, Any]], run_seeds: Mapping[str, Mapping[str, int]]) -> dict[str, Any]:
    """One document from the runs' results documents (`runs`: label -> results.json content).

    A method is aggregated over the runs that have it (its stats' `n`); `partial` names the methods
    some runs do not have yet (a run still going), and their `runs` list says which.
    """
    labels = list(runs)
    if not labels:
        raise ValueError("aggregate needs at least one run")
    first = runs[labels[0]]
    k = len(first["tasks"])
    for label in labels[1:]:
        if [t.get("index") for t in runs[label]["tasks"]] != [t.get("index") for t in first["tasks"]]:
            raise ValueError(f"run {label} has another task sequence than run {labels[0]}")
    names: list[str] = []
    for label in labels:
        names += [n for n in runs[label]["methods"] if n not in names]
    methods: dict[str, Any] = {}
    for name in names:
        have = [label for label in labels if name in runs[label]["methods"]]
        entries = [runs[label]["methods"][name] for label in have]
        mean, std = _matrix_stats([e["scores"] for e in entries])
        methods[name] = {
            "runs": have,
            **{metric: stats([_metric(e, metric) for e in entries]) for metric in SUMMARY_METRICS},
            "final_scores": [stats([e["final_scores"][j] for e in entries]) for j in range(k)],
            "scores_mean": mean,
            "scores_std": std,
            "train_seconds": stats([e["wall_time"]["train_seconds"] for e in entries]),
        }
    return {
        "format": AGGREGATE_FORMAT,
        "version": AGGREGATE_VERSION,
        "family": first.get("family"),
        "profile": first.get("profile"),
        "tasks": first["tasks"],
        "evaluation": first.get("evaluation"),
        "config": first.get("config"),
        "runs": [{"label": label, **run_seeds[label]} for label in labels],
        "methods": methods,
        "partial": [n for n in names if len(methods[n]["runs"]) < len(labels)],
        "comparisons": comparisons(runs, labels, names),
    }


def _metric(entry: Mapping[str, Any], metric: str) -> float | None:
    """A method entry's metric; one a results document predates (learned_average) from its score matrix."""
    return entry[metric] if metric in entry else continual_metrics(entry["scores"])[metric]


def gap_and_ratio(a: float | None, f: float | None, o: float | None) -> tuple[float | None, float | None]:
    """(gap closed (a - f) / (o - f), ratio to oracle a / o) of final averages; None where undefined."""
    if None in (a, f, o):
        return None, None
    return ((a - f) / (o - f) if abs(o - f) > 1e-9 else None), (a / o if abs(o) > 1e-9 else None)


def gap_closed_interval(a: Sequence[float], f: Sequence[float], o: Sequence[float]) -> list[float] | None:
    """Fieller's 95% interval for the gap closed mean(a - f) / mean(o - f), paired by run (ours).

    The target reads the ratio of the means (`gap_and_ratio`); this only says how far the seeds pin it
    down. With x = a - f and y = o - f per run, the G that a paired t-test of mean(x - G y) = 0 does not
    reject: (mean_x - G mean_y)^2 <= t^2 var(mean_x - G mean_y), a quadratic in G. None with fewer than
    two runs, or when mean_y itself is not clear of zero at 95% (the set is then unbounded).
    """
    x = np.asarray(a, dtype=float) - np.asarray(f, dtype=float)
    y = np.asarray(o, dtype=float) - np.asarray(f, dtype=float)
    n = len(x)
    if n < 2 or not (np.isfinite(x).all() and np.isfinite(y).all()):
        return None
    t2 = t975(n - 1) ** 2
    (vxx, vxy), (_, vyy) = np.cov(x, y, ddof=1) / n              # variances of the two means, and covariance
    mx, my = float(x.mean()), float(y.mean())
    qa, qb, qc = my * my - t2 * vyy, -2.0 * (mx * my - t2 * vxy), mx * mx - t2 * vxx
    disc = qb * qb - 4.0 * qa * qc
    if qa <= 0 or disc < 0:
        return None
    root = math.sqrt(disc)
    return [(-qb - root) / (2 * qa), (-qb + root) / (2 * qa)]


def quality_targets(a: float | None, f: float | None, o: float | None,
                    runs: tuple[Sequence[float | None], ...] | None = None) -> dict[str, Any]:
    """The targets read from three mean final averages (method, finetune, oracle): gap closed, ratio to
    oracle, and whether the oracle is above finetune (else the gap is not a gap); None where undefined.
    With `runs` (the three methods' final averages per run, paired) also the gap closed's Fieller 95%
    interval, where every run has all three."""
    gap, ratio = gap_and_ratio(a, f, o)
    out = {"gap_closed": gap, "ratio_to_oracle": ratio,
           "oracle_above_finetune": None if None in (o, f) else o > f}
    if runs is not None:
        rows = [r for r in zip(*runs, strict=True) if None not in r]
        out["gap_closed_ci95"] = gap_closed_interval(*zip(*rows, strict=True)) if rows else None
        out["gap_closed_paired_runs"] = len(rows)
    return out


def interval_text(s: Mapping[str, Any], signed: bool = False) -> str | None:
    """'[lo, hi]' of a stats block's 95% interval (3 decimals), None when it has none (n < 2)."""
    if not s["ci95"]:
        return None
    lo, hi = s["ci95"]
    return f"[{lo:+.3f}, {hi:+.3f}]" if signed else f"[{lo:.3f}, {hi:.3f}]"


def gap_interval_text(targets: Mapping[str, Any]) -> str:
    """' (95% [lo, hi])' of a targets block's gap-closed interval, ' (95% unbounded)' where two or more
    paired runs leave it unbounded, '' where it was not computed (one run, or a block without it)."""
    ci = targets.get("gap_closed_ci95")
    if ci:
        return f" (95% [{ci[0]:.3f}, {ci[1]:.3f}])"
    return " (95% unbounded)" if targets.get("gap_closed_paired_runs", 0) >= 2 else ""


def comparisons(runs: Mapping[str, Mapping[str, Any]], labels: Sequence[str],
                methods: Sequence[str]) -> dict[str, Any]:
    """Each replay method against finetune and oracle on the final average (the quality targets),
    over the runs that have all the methods compared."""
    def finals(name: str, over: Sequence[str]) -> list[float | None]:
        return [runs[label]["methods"][name]["final_average"] for label in over]

    def having(*names: str) -> list[str]:
        return [label for label in labels if all(n in runs[label]["methods"] for n in names)]

    out: dict[str, Any] = {}
    if "finetune" not in methods:
        return out
    for name in methods:
        if name in REFERENCES:
            continue
        over = having(name, "finetune")
        a, f = finals(name, over), finals("finetune", over)
        entry: dict[str, Any] = {
            "margin_over_finetune": stats([None if x is None or y is None else x - y for x, y in zip(a, f,
                                                                                                    strict=True)])}
        over3 = having(name, "finetune", "oracle")
        if over3:
            per_run = tuple(finals(n, over3) for n in (name, "finetune", "oracle"))
            ma, mf, mo = (stats(values)["mean"] for values in per_run)
            if None not in (ma, mf, mo):
                entry["runs_with_oracle"] = len(over3)
                entry.update(quality_targets(ma, mf, mo, per_run))
        out[name] = entry
    return out


# --------------------------------------------------------------------------------------------
# Tables


def _pm(s: Mapping[str, Any], width: int = 0) -> str:
    if s["mean"] is None:
        text = "-"
    elif s["std"] is None:
        text = f"{s['mean']:.3f}"
    else:
        text = f"{s['mean']:.3f} ± {s['std']:.3f}"
    return f"{text:>{width}}" if width else text


def format_aggregate_table(doc: Mapping[str, Any]) -> str:
    """Mean ± std over runs per method: final average, learned average, forgetting, BWT, per-task final scores."""
    k = len(doc["tasks"])
    n = len(doc["runs"])
    head = (f"{'method':12s} {'final avg':>15s} {'learned avg':>15s} {'forget':>15s} {'BWT':>15s} "
            + " ".join(f"{'task' + str(j):>15s}" for j in range(k)))
    lines = [f"{doc.get('family')}: mean ± std over {n} run(s)", head, "-" * len(head)]
    for name, m in doc["methods"].items():
        lines.append(f"{name:12s} {_pm(m['final_average'], 15)} {_pm(m['learned_average'], 15)} "
                     f"{_pm(m['mean_forgetting'], 15)} "
                     f"{_pm(m['backward_transfer'], 15)} " + " ".join(_pm(s, 15) for s in m["final_scores"]))
    for name, c in doc["comparisons"].items():
        margin = c["margin_over_finetune"]
        ci = interval_text(margin)
        text = f"{name} - finetune: {_pm(margin)}" + (f", 95% interval {ci}" if ci else "")
        if c.get("gap_closed") is not None:
            text += (f"; gap closed {c['gap_closed']:.3f}{gap_interval_text(c)}, "
                     f"ratio to oracle {c['ratio_to_oracle']:.3f}")
        lines.append(text)
    if doc.get("partial"):
        lines.append(f"(not in every run yet: {', '.join(doc['partial'])})")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# docs/results/summary.json and the README table


def summary_entry(doc: Mapping[str, Any]) -> dict[str, Any]:
    """One family's entry of summary.json: per method the per-run values of each metric, in the order of
    `seeds` / `collect_seeds` (null where that run has not got the method yet)."""
    return {
        "seeds": [r["seed"] for r in doc["runs"]],
        "collect_seeds": [r["collect_seed"] for r in doc["runs"]],
        "tasks": [t.get("params") for t in doc["tasks"]],
        "profile": doc.get("profile"),
        "budget": _budget(doc.get("config") or {}),
        "config": doc.get("config"),        # the whole learner config: is the entry a profile as shipped?
        "evaluation": doc.get("evaluation"),
        "methods": {name: {metric: _per_run(doc, m, metric) for metric in SUMMARY_METRICS}
                    for name, m in doc["methods"].items()},
    }


def _budget(config: Mapping[str, Any]) -> dict[str, Any]:
    """The training budget a reader needs to judge the numbers (the learner config's step counts)."""
    def get(path: str):
        node: Any = config
        for part in path.split("."):
            node = node.get(part) if isinstance(node, Mapping) else None
        return node

    keys = ("behavior.epochs", "behavior.steps", "state.steps", "critic.steps", "replay.steps",
            "behavior.task_conditioned")
    out = {k: get(k) for k in keys if get(k) is not None}
    out.update({k: get(k) for k in ("behavior.ema", "behavior.distill", "behavior.newest_first_epochs",
                                    "behavior.condition_dropout", "state.distill", "critic.warm_steps",
                                    "acting.shared_candidates")
                if get(k)})                                               # ours, when on
    out.update({k: get(k) for k in ("critic.distill_lambda", "replay.pseudo_ratio")
                if get(k) not in (None, 1, 1.0)})                        # the paper's 1 goes unsaid
    if out.get("behavior.epochs") is not None:
        out.pop("behavior.steps", None)          # epochs size the behaviour phase; its steps are moot
    return {k: int(v) if isinstance(v, float) and v.is_integer() else v for k, v in out.items()}


def _per_run(doc: Mapping[str, Any], method: Mapping[str, Any], metric: str) -> list[float | None]:
    """The method's values in the order of doc["runs"], None for a run that does not have the method yet."""
    by_run = dict(zip(method["runs"], method[metric]["values"], strict=True))
    return [by_run.get(r["label"]) for r in doc["runs"]]


def merge_summary(summary: Mapping[str, Any] | None, family: str, entry: Mapping[str, Any]) -> dict[str, Any]:
    families = dict((summary or {}).get("families", {}))
    families[family] = dict(entry)
    return {"families": dict(sorted(families.items()))}


def update_summary(path, family: str, doc: Mapping[str, Any]):
    """Merge `doc` (an aggregate) into the summary file at `path` as `family`'s entry; the path."""
    import json
    from pathlib import Path

    from cugro_ros.core.evaluation.report import write_json

    path = Path(path)
    current = None
    if path.is_file():
        try:
            current = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON ({exc}); move it away to start a new summary") from None
        if not isinstance(current, dict) or not isinstance(current.get("families", {}), dict):
            raise ValueError(f"{path}: not a results summary (no 'families' object)")
    return write_json(path, merge_summary(current, family, summary_entry(doc)))


def _tasks_text(params: Sequence[Mapping[str, Any]]) -> str:
    """'goal_velocity 0.075 / 0.45 / 1.2' (one shared parameter), else 'a 1, b 2; a 3, b 4'."""
    def show(v: Any) -> str:
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    keys = {tuple(p) for p in params}
    if len(keys) == 1 and len(next(iter(keys))) == 1:
        (key,) = next(iter(keys))
        return f"{key} " + " / ".join(show(p[key]) for p in params)
    return "; ".join(", ".join(f"{k} {show(v)}" for k, v in p.items()) for p in params)


RUN_ONLY_KEYS = ("seed", "evaluation", "log_every")   # what a run may set without leaving its profile


def as_shipped(entry: Mapping[str, Any], shipped: Mapping[str, Any]) -> bool:
    """Whether a summary entry's runs used `shipped` (a profile's config as a dict) unchanged, up to the
    learner seed, the evaluation episodes and the logging (RUN_ONLY_KEYS). An entry recorded without its
    config (before summary.json kept it) is not."""
    import json

    config = entry.get("config")
    if not isinstance(config, Mapping):
        return False
    ran, profile = (json.loads(json.dumps(c)) for c in (config, shipped))   # tuples and lists compare equal
    for key in RUN_ONLY_KEYS:
        ran.pop(key, None)
        profile.pop(key, None)
    return ran == profile


def format_summary_table(summary: Mapping[str, Any], shipped: str | None = None) -> str:
    """The README's results table (Markdown) from summary.json: mean ± std and the targets' ratios.
    `shipped`: the profile the entries ran as shipped (the caller has selected them); their notes say so."""
    notes = []
    for family, entry in summary["families"].items():
        budget = ", ".join(f"{k} {v}" for k, v in (entry.get("budget") or {}).items())
        ev = entry.get("evaluation") or {}
        runs = ", ".join(f"({c}, {s})" for c, s in zip(entry.get("collect_seeds", []), entry.get("seeds", []),
                                                          strict=False))
        tasks = _tasks_text([p for p in entry.get("tasks") or [] if isinstance(p, Mapping)])
        notes.append(f"- {family}: " + (f"tasks {tasks}; " if tasks else "")
                     + (f"profile `{shipped}` as shipped ({budget}); " if shipped else
                        f"profile `{entry.get('profile')}` with {budget or 'its own budget'}; ")
                     + f"{ev.get('episodes')} evaluation episodes per cell from seed {ev.get('seed')}; "
                     f"runs (collection seed, learner seed): {runs}")
    lines = notes + ["", "| family | method | runs | final average | learned average | mean forgetting | BWT "
                             "| gap closed (95%) | vs oracle |",
                     "|---|---|---|---|---|---|---|---|---|"]
    for family, entry in summary["families"].items():
        cells = {name: {metric: stats(m.get(metric, [])) for metric in SUMMARY_METRICS}
                 for name, m in entry["methods"].items()}
        f, o = (cells.get(ref, {}).get("final_average", {}).get("mean") for ref in ("finetune", "oracle"))
        for name, c in cells.items():
            fa = c["final_average"]
            # the per-seed lists are aligned by seed (summary.json); without both references there is no gap
            paired = (None if None in (f, o) else
                      tuple(entry["methods"][n].get("final_average", []) for n in (name, "finetune", "oracle")))
            targets = {} if name in REFERENCES else quality_targets(fa["mean"], f, o, runs=paired)
            gap, ratio = targets.get("gap_closed"), targets.get("ratio_to_oracle")
            shown = (["-", "-"] if gap is None else
                     [f"{gap:.3f}{gap_interval_text(targets)}", "-" if ratio is None else f"{ratio:.3f}"])
            lines.append(f"| {family} | {name} | {fa['n']} | {_pm(fa)} | {_pm(c['learned_average'])} "
                         f"| {_pm(c['mean_forgetting'])} "
                         f"| {_pm(c['backward_transfer'])} | {shown[0]} | {shown[1]} |")
    return "\n".join(lines)


README_BEGIN = "<!-- results-summary:begin (generated from docs/results/summary.json: cugro results-summary) -->"
README_END = "<!-- results-summary:end -->"


def replace_readme_table(readme: str, table: str) -> str:
    """`readme` with the text between the markers replaced by `table`; ValueError without markers."""
    start, end = readme.find(README_BEGIN), readme.find(README_END)
    if start < 0 or end < start:
        raise ValueError(f"the README has no '{README_BEGIN}' ... '{README_END}' block")
    return readme[:start + len(README_BEGIN)] + "\n" + table + "\n" + readme[end:]


# --------------------------------------------------------------------------------------------
# Plots


def plot_aggregate(doc: Mapping[str, Any], out_dir) -> list:
    """final_scores.png: per task and method, mean over runs with the 95% interval (none with one run);
    scores_<method>.png: the S matrix averaged over runs."""
    from pathlib import Path

    from cugro_ros.core.evaluation.report import plot_final_scores, plot_score_matrix

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    k, n = len(doc["tasks"]), len(doc["runs"])
    bars = {}
    for name, m in doc["methods"].items():
        cells = m["final_scores"]
        heights = [np.nan if c["mean"] is None else c["mean"] for c in cells]
        err = [[0.0 if c["ci95"] is None else c["mean"] - c["ci95"][0] for c in cells],
               [0.0 if c["ci95"] is None else c["ci95"][1] - c["mean"] for c in cells]]
        bars[name] = (heights, err)
    paths = [plot_final_scores(bars, k, f"{doc.get('family')}: mean and 95% interval over {n} run(s)",
                               out_dir / "final_scores.png")]
    for name, m in doc["methods"].items():
        paths.append(plot_score_matrix(m["scores_mean"], f"{name}: mean normalised score, {n} run(s)",
                                       out_dir / f"scores_{name}.png"))
    return paths
