"""What one change does: a method in two multi-seed benchmarks (aggregate.json), paired run by run.

Two benchmark directories that differ in one setting (e.g. `--set replay.steps=100`) and share
their datasets and learner seeds give, per run r (same collection seed, same learner seed),

    d_r = variant_r - base_r        for each metric: final average, forgetting, BWT, each task's final score
    stats(d_1..d_n)                 mean, std, 95% interval (aggregate.stats): the change's effect

Pairing removes the spread the seeds share (a hard sequence is hard for both), so the interval of
the difference is narrower than the two aggregates' intervals suggest. Runs only one side has are
left out and counted.

`against_references` is the other question a variant run asks: a method run alone with a new option,
scored beside a benchmark that has the finetune and oracle (same datasets, seeds and episodes), gets
the quality targets (margin over finetune, gap closed, ratio to oracle) against those baselines.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from cugro_ros.core.evaluation.aggregate import (
    AGGREGATE_FORMAT,
    SUMMARY_METRICS,
    gap_interval_text,
    interval_text,
    quality_targets,
    stats,
)

COMPARISON_FORMAT = "cugro-comparison"


def _per_label(method: Mapping[str, Any], key: str, index: int | None = None) -> dict[str, float | None]:
    block = method[key] if index is None else method[key][index]
    return dict(zip(method["runs"], block["values"], strict=True))


def _method(doc: Mapping[str, Any], name: str, where: str) -> Mapping[str, Any]:
    try:
        return doc["methods"][name]
    except KeyError:
        raise ValueError(f"{where} has no method '{name}' (has: {', '.join(doc.get('methods', {}))})") from None


def _check_pair(base: Mapping[str, Any], variant: Mapping[str, Any], base_name: str, variant_name: str) -> None:
    for doc, name in ((base, base_name), (variant, variant_name)):
        if not isinstance(doc, Mapping) or doc.get("format") != AGGREGATE_FORMAT:
            got = doc.get("format") if isinstance(doc, Mapping) else type(doc).__name__
            raise ValueError(f"{name} is not a benchmark aggregate (format {got!r}, want {AGGREGATE_FORMAT!r}: "
                             f"the aggregate.json of `cugro benchmark-continual --seeds`)")
    if [t.get("index") for t in base["tasks"]] != [t.get("index") for t in variant["tasks"]]:
        raise ValueError(f"{base_name} and {variant_name} are benchmarks of different task sequences")


def compare(base: Mapping[str, Any], variant: Mapping[str, Any], method: str = "cugro",
            variant_method: str | None = None, base_name: str = "base",
            variant_name: str = "variant") -> dict[str, Any]:
    """The paired comparison document of `method` in `base` against `variant_method` (default: the same)
    in `variant`; both are aggregate documents of the same task sequence."""
    variant_method = variant_method or method
    _check_pair(base, variant, base_name, variant_name)
    a, b = _method(base, method, base_name), _method(variant, variant_method, variant_name)
    paired = [label for label in a["runs"] if label in b["runs"]]
    if not paired:
        raise ValueError(f"{base_name} and {variant_name} share no run (labels {a['runs']} vs {b['runs']})")
    rows: dict[str, Any] = {}
    keys = [(m, m, None) for m in SUMMARY_METRICS] + [
        (f"task{j}_final", "final_scores", j) for j in range(len(base["tasks"]))] + [
        ("train_seconds", "train_seconds", None)]
    for name, key, index in keys:
        va, vb = _per_label(a, key, index), _per_label(b, key, index)
        xs, ys = [va[label] for label in paired], [vb[label] for label in paired]
        rows[name] = {"base": stats(xs), "variant": stats(ys),
                      "difference": stats([None if x is None or y is None else y - x
                                           for x, y in zip(xs, ys, strict=True)])}
    return {"format": COMPARISON_FORMAT, "base": {"name": base_name, "method": method},
            "variant": {"name": variant_name, "method": variant_method}, "runs": paired,
            "unpaired": sorted(set(a["runs"]) ^ set(b["runs"])), "metrics": rows}


def against_references(references: Mapping[str, Any], variant: Mapping[str, Any], method: str = "cugro",
                       references_name: str = "references", variant_name: str = "variant") -> dict[str, Any]:
    """The quality targets of `method` in `variant` against the finetune and oracle of `references`, for a
    variant run without its own baselines (e.g. one method with a new option beside an entry's benchmark):
    per run (same label) the margin over finetune, and over the runs all three have the gap closed
    (mean A - mean F) / (mean O - mean F) and the ratio to oracle, as the aggregate computes them."""
    _check_pair(references, variant, references_name, variant_name)
    a = _per_label(_method(variant, method, variant_name), "final_average")
    f = _per_label(_method(references, "finetune", references_name), "final_average")
    o = _per_label(_method(references, "oracle", references_name), "final_average")
    over = [label for label in f if label in a and label in o]   # the references' order, as compare's base
    if not over:
        raise ValueError(f"{variant_name} and {references_name} share no run (labels {list(a)} vs {list(f)})")
    finals = {name: stats([values[label] for label in over]) for name, values in
              ((method, a), ("finetune", f), ("oracle", o))}
    margin = stats([None if a[label] is None or f[label] is None else a[label] - f[label] for label in over])
    targets = quality_targets(*(finals[name]["mean"] for name in (method, "finetune", "oracle")),
                              runs=tuple(finals[name]["values"] for name in (method, "finetune", "oracle")))
    return {"method": method, "references": references_name, "variant": variant_name, "runs": over,
            "unpaired": sorted(set(a) ^ set(over)), "final_average": finals, "margin_over_finetune": margin,
            **targets}


def format_against_references(doc: Mapping[str, Any]) -> str:
    finals, m = doc["final_average"], doc["margin_over_finetune"]
    ci = interval_text(m, signed=True)
    ci = f", 95% {ci}" if ci else ""
    gap = "-" if doc["gap_closed"] is None else f"{doc['gap_closed']:.3f}{gap_interval_text(doc)}"
    ratio = "-" if doc["ratio_to_oracle"] is None else f"{doc['ratio_to_oracle']:.3f}"
    return (f"{doc['method']} ({doc['variant']}) against finetune and oracle of {doc['references']}, "
            f"{len(doc['runs'])} run(s)" + (f"; left out: {', '.join(doc['unpaired'])}" if doc["unpaired"] else "")
            + f"\nfinal average: {doc['method']} {_num(finals[doc['method']])}, finetune {_num(finals['finetune'])}, "
            f"oracle {_num(finals['oracle'])}\nmargin over finetune {_num(m, signed=True)}{ci}; gap closed {gap}, "
            f"ratio to oracle {ratio}")


def _num(s: Mapping[str, Any], signed: bool = False) -> str:
    if s["mean"] is None:
        return "-"
    text = f"{s['mean']:+.3f}" if signed else f"{s['mean']:.3f}"
    return text if s["std"] is None else f"{text} ± {s['std']:.3f}"


def format_comparison(doc: Mapping[str, Any]) -> str:
    """A Markdown table: per metric base and variant (mean ± std) and the paired difference with its interval."""
    b, v = doc["base"], doc["variant"]
    lines = [f"{v['method']} ({v['name']}) against {b['method']} ({b['name']}), {len(doc['runs'])} paired run(s)"
             + (f"; unpaired, left out: {', '.join(doc['unpaired'])}" if doc["unpaired"] else ""),
             "", "| metric | base | variant | variant - base | 95% interval |", "|---|---|---|---|---|"]
    for name, row in doc["metrics"].items():
        d = row["difference"]
        if name == "train_seconds":   # seconds: whole numbers, no spread (machine load, not the change)
            if d["mean"] is not None:
                lines.append(f"| {name} | {row['base']['mean']:.0f} | {row['variant']['mean']:.0f} | "
                             f"{d['mean']:+.0f} | - |")
            continue
        ci = interval_text(d, signed=True) or "-"
        lines.append(f"| {name} | {_num(row['base'])} | {_num(row['variant'])} | {_num(d, signed=True)} | {ci} |")
    return "\n".join(lines)
