"""Statistics over seeds, the summary file and the README table generated from it."""

import json
import math
from pathlib import Path

import pytest

from cugro_ros.cli import main as cugro_main
from cugro_ros.core.evaluation.aggregate import (
    README_BEGIN,
    README_END,
    aggregate,
    as_shipped,
    format_aggregate_table,
    format_summary_table,
    gap_closed_interval,
    merge_summary,
    replace_readme_table,
    stats,
    summary_entry,
    t975,
)

ROOT = Path(__file__).resolve().parents[1]


def test_stats_are_mean_sample_std_and_the_t_interval():
    s = stats([1.0, 2.0, 3.0])
    assert s["mean"] == 2.0 and s["std"] == 1.0 and s["n"] == 3
    half = 4.302652729911275 / math.sqrt(3)           # t_{0.975, 2}
    assert s["ci95"] == pytest.approx([2.0 - half, 2.0 + half])
    one = stats([0.5])
    assert one["mean"] == 0.5 and one["std"] is None and one["ci95"] is None
    gaps = stats([0.4, None, 0.6])
    assert gaps["n"] == 2 and gaps["missing"] == 1 and gaps["mean"] == pytest.approx(0.5)
    assert stats([])["mean"] is None
    assert t975(31) == pytest.approx(2.039513, abs=1e-4) and t975(100) == pytest.approx(1.983972, abs=1e-5)


def _doc(finals: dict[str, float], index_offset: int = 0) -> dict:
    k = 2
    methods = {}
    for name, f in finals.items():
        scores = [[f, None], [f, f]]
        methods[name] = {"scores": scores, "final_scores": [f, f], "final_average": f, "mean_forgetting": 0.1,
                         "backward_transfer": -0.1, "wall_time": {"train_seconds": 10.0}}
    return {"family": "fam", "profile": "test", "tasks": [{"index": i + index_offset, "params": {"p": i}}
                                                          for i in range(k)],
            "evaluation": {"episodes": 1, "seed": 7}, "methods": methods}


def test_margins_are_paired_and_the_gap_uses_the_means():
    runs = {"a": _doc({"finetune": 0.5, "oracle": 0.9, "cugro": 0.8}),
            "b": _doc({"finetune": 0.7, "oracle": 1.1, "cugro": 1.1, "noise": 0.2})}
    agg = aggregate(runs, {"a": {"collect_seed": 0, "seed": 0}, "b": {"collect_seed": 0, "seed": 1}})
    assert list(agg["methods"]) == ["finetune", "oracle", "cugro", "noise"] and agg["partial"] == ["noise"]
    assert agg["methods"]["noise"]["runs"] == ["b"] and agg["methods"]["noise"]["final_average"]["n"] == 1
    assert agg["comparisons"]["noise"]["margin_over_finetune"]["values"] == pytest.approx([-0.5])  # run b only
    assert summary_entry(agg)["methods"]["noise"]["final_average"] == [None, 0.2]
    # learned average: these documents predate the key, so it comes from the score matrices' diagonals
    assert agg["methods"]["cugro"]["learned_average"]["values"] == pytest.approx([0.8, 1.1])
    c = agg["comparisons"]["cugro"]
    assert c["margin_over_finetune"]["values"] == pytest.approx([0.3, 0.4])
    assert c["gap_closed"] == pytest.approx((0.95 - 0.6) / (1.0 - 0.6))
    assert c["ratio_to_oracle"] == pytest.approx(0.95)
    assert agg["methods"]["cugro"]["scores_mean"][1][0] == pytest.approx(0.95)
    assert agg["methods"]["cugro"]["scores_mean"][0][1] is None
    with pytest.raises(ValueError, match="another task sequence"):
        aggregate({"a": runs["a"], "c": _doc({"finetune": 0.5}, index_offset=3)},
                  {"a": {"collect_seed": 0, "seed": 0}, "c": {"collect_seed": 0, "seed": 1}})


def test_summary_entries_merge_by_family_and_make_the_table():
    runs = {"a": _doc({"finetune": 0.5, "oracle": 0.9, "cugro": 0.8})}
    agg = aggregate(runs, {"a": {"collect_seed": 0, "seed": 0}})
    summary = merge_summary({"families": {"other": {"methods": {}}}}, "fam", summary_entry(agg))
    assert list(summary["families"]) == ["fam", "other"]
    assert summary["families"]["fam"]["methods"]["cugro"]["final_average"] == [0.8]
    table = format_summary_table(summary)
    assert "| fam | cugro | 1 | 0.800 | 0.800 | 0.100 | -0.100 | 0.750 | 0.889 |" in table
    with pytest.raises(ValueError, match="no"):
        replace_readme_table("no markers here", table)
    text = f"head\n{README_BEGIN}\nold\n{README_END}\ntail\n"
    assert replace_readme_table(text, "NEW") == f"head\n{README_BEGIN}\nNEW\n{README_END}\ntail\n"


def test_results_summary_rewrites_and_checks_a_readme(tmp_path, capsys):
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps(merge_summary(None, "fam", summary_entry(
        aggregate({"a": _doc({"finetune": 0.5, "cugro": 0.6})}, {"a": {"collect_seed": 0, "seed": 0}})))))
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n{README_BEGIN}\nstale\n{README_END}\n")
    assert cugro_main(["results-summary", "--summary", str(summary), "--readme", str(readme), "--check"]) == 1
    assert cugro_main(["results-summary", "--summary", str(summary), "--readme", str(readme)]) == 0
    assert cugro_main(["results-summary", "--summary", str(summary), "--readme", str(readme), "--check"]) == 0
    assert "| fam | cugro | 1 | 0.600 |" in readme.read_text()
    (tmp_path / "bad.json").write_text("{")
    capsys.readouterr()
    assert cugro_main(["results-summary", "--summary", str(tmp_path / "bad.json")]) == 2
    assert "bad.json: not a readable results summary" in capsys.readouterr().err


def test_the_readme_table_is_the_shipped_profiles_and_the_record_has_every_entry():
    """README: only the entries that ran the `cpu` profile as shipped; quality.md: every entry."""
    summary = str(ROOT / "docs" / "results" / "summary.json")
    assert cugro_main(["results-summary", "--summary", summary, "--shipped", "cpu",
                       "--readme", str(ROOT / "README.md"), "--check"]) == 0
    assert cugro_main(["results-summary", "--summary", summary,
                       "--readme", str(ROOT / "docs" / "experiments" / "quality.md"), "--check"]) == 0


def test_only_an_entry_that_ran_the_profile_unchanged_is_as_shipped(tmp_path, capsys):
    """Seed and evaluation may differ; one other key (here critic.steps) makes the entry not the profile's."""
    from cugro_ros.core.cugro.config import load_config

    shipped = load_config("test")
    seeds = {"a": {"collect_seed": 0, "seed": 3}}
    entries = {}
    for name, config in (("same", shipped.replace(seed=3)),
                         ("changed", shipped.replace(**{"critic.steps": shipped.critic.steps + 1})),
                         ("old", None)):
        doc = {**_doc({"finetune": 0.5, "cugro": 0.6}), "evaluation": {"episodes": 20, "seed": 70000}}
        if config is not None:
            doc["config"] = {**config.to_dict(), "evaluation": {"episodes": 20, "seed": 70000}}
        entries[name] = summary_entry(aggregate({"a": doc}, seeds))
    assert [n for n, e in entries.items() if as_shipped(e, shipped.to_dict())] == ["same"]
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps({"families": entries}))
    capsys.readouterr()
    assert cugro_main(["results-summary", "--summary", str(summary), "--shipped", "test"]) == 0
    table = capsys.readouterr().out
    assert "- same: " in table and "profile `test` as shipped (" in table
    assert "changed" not in table and "old" not in table
    assert cugro_main(["results-summary", "--summary", str(summary), "--shipped", "nosuch"]) == 2
    assert "--shipped nosuch" in capsys.readouterr().err


def test_the_table_notes_name_each_entrys_tasks():
    from cugro_ros.core.evaluation.aggregate import _tasks_text

    assert _tasks_text([{"goal_velocity": 0.075}, {"goal_velocity": 1.8063436}]) == "goal_velocity 0.075 / 1.81"
    assert _tasks_text([{"a": 1, "b": 2.0}, {"a": 3, "b": 4.5}]) == "a 1, b 2; a 3, b 4.5"


def test_a_comparison_pairs_runs_by_label_and_matches_the_finetune_margin(tmp_path, capsys):
    """results-compare: differences per run (same label), unpaired runs left out; cugro against finetune in
    one benchmark is exactly the aggregate's own margin."""
    from cugro_ros.core.evaluation.compare import compare, format_comparison

    seeds = {"a": {"collect_seed": 0, "seed": 0}, "b": {"collect_seed": 0, "seed": 1},
             "c": {"collect_seed": 0, "seed": 2}}
    base = aggregate({"a": _doc({"finetune": 0.5, "cugro": 0.8}), "b": _doc({"finetune": 0.7, "cugro": 0.9})},
                     {k: seeds[k] for k in "ab"})
    variant = aggregate({"b": _doc({"cugro": 1.0}), "a": _doc({"cugro": 0.6}), "c": _doc({"cugro": 0.1})}, seeds)
    doc = compare(base, variant)
    assert doc["runs"] == ["a", "b"] and doc["unpaired"] == ["c"]          # c has no base: left out
    final = doc["metrics"]["final_average"]
    assert final["difference"]["values"] == pytest.approx([-0.2, 0.1])       # paired by label, not by position
    assert final["variant"]["mean"] == pytest.approx(0.8) and doc["metrics"]["task1_final"]["base"]["n"] == 2
    own = compare(base, base, "finetune", "cugro")
    assert own["metrics"]["final_average"]["difference"]["values"] == pytest.approx(
        base["comparisons"]["cugro"]["margin_over_finetune"]["values"])
    assert "| final_average | 0.850 ± 0.071 | 0.800 ± 0.283 | -0.050 ± 0.212 |" in format_comparison(doc)
    with pytest.raises(ValueError, match="no method 'noise'"):
        compare(base, variant, "noise")
    other = aggregate({"a": _doc({"cugro": 0.8}, index_offset=3)}, {"a": seeds["a"]})
    with pytest.raises(ValueError, match="different task sequences"):
        compare(base, other)
    (tmp_path / "base").mkdir()
    (tmp_path / "base" / "aggregate.json").write_text(json.dumps(base))
    (tmp_path / "variant.json").write_text(json.dumps(variant))
    assert cugro_main(["results-compare", str(tmp_path / "base"), str(tmp_path / "variant.json"),
                       "--json", str(tmp_path / "cmp.json")]) == 0
    assert "2 paired run(s); unpaired, left out: c" in capsys.readouterr().out
    assert json.loads((tmp_path / "cmp.json").read_text())["format"] == "cugro-comparison"
    assert cugro_main(["results-compare", str(tmp_path / "missing"), str(tmp_path / "variant.json")]) == 2
    # a results.json (one seed) or another JSON file given by mistake: said so, not a bare KeyError ('tasks')
    (tmp_path / "results.json").write_text(json.dumps({"format": "cugro-results", "methods": {}}))
    capsys.readouterr()
    assert cugro_main(["results-compare", str(tmp_path / "results.json"), str(tmp_path / "variant.json")]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'results.json'} is not a benchmark aggregate (format 'cugro-results'" in err, err


def test_the_gap_closed_interval_is_fiellers_paired_by_run():
    """Information beside the target (which reads the ratio of the means): Fieller's 95% set for
    mean(a - f) / mean(o - f). Its ends solve the paired t-test's equality; with a denominator that does
    not vary it is the numerator's t interval scaled; it is None when the denominator is not clear of zero."""
    import numpy as np

    a, f, o = [0.96, 0.95, 0.97, 0.955, 0.962], [0.90, 0.93, 0.92, 0.89, 0.94], [0.975, 0.97, 0.978, 0.972, 0.976]
    lo, hi = gap_closed_interval(a, f, o)
    x, y = np.subtract(a, f), np.subtract(o, f)
    gap = x.mean() / y.mean()
    assert lo < gap < hi
    t = t975(len(x) - 1)
    for g in (lo, hi):                     # (mean(x - g y))^2 = t^2 var(x - g y) / n at both ends
        d = x - g * y
        assert d.mean() ** 2 == pytest.approx(t * t * d.var(ddof=1) / len(d), rel=1e-9)
    steady = gap_closed_interval([0.8, 1.1], [0.5, 0.7], [0.9, 1.1])    # o - f = 0.4 in both runs
    assert steady == pytest.approx([v / 0.4 for v in stats([0.3, 0.4])["ci95"]])
    assert gap_closed_interval([0.8], [0.5], [0.9]) is None
    assert gap_closed_interval([0.8, 0.9, 0.85], [0.5, 0.6, 0.55], [0.9, 0.4, 0.62]) is None  # o - f straddles 0
    runs = {"a": _doc({"finetune": 0.5, "oracle": 0.9, "cugro": 0.8}),
            "b": _doc({"finetune": 0.7, "oracle": 1.1, "cugro": 1.1})}
    agg = aggregate(runs, {"a": {"collect_seed": 0, "seed": 0}, "b": {"collect_seed": 0, "seed": 1}})
    assert agg["comparisons"]["cugro"]["gap_closed_ci95"] == pytest.approx(steady)
    assert "gap closed 0.875 (95% [-0.713, 2.463])" in format_aggregate_table(agg)
    wide = {label: _doc({"finetune": fin, "oracle": ora, "cugro": cug}) for label, (fin, ora, cug) in
            {"a": (0.5, 0.9, 0.8), "b": (0.6, 0.4, 0.9), "c": (0.55, 0.62, 0.85)}.items()}
    seeds = {label: {"collect_seed": 0, "seed": i} for i, label in enumerate(wide)}
    unbounded = aggregate(wide, seeds)["comparisons"]["cugro"]
    assert unbounded["gap_closed_ci95"] is None and unbounded["gap_closed_paired_runs"] == 3
    assert "(95% unbounded)" in format_aggregate_table(aggregate(wide, seeds))
    # a summary family without its oracle yet (and a seed not finished): no gap, no interval, no error
    partial = {"families": {"fam": {"seeds": [0, 1, 2], "methods": {
        "cugro": {"final_average": [0.8, None, 0.9]}, "finetune": {"final_average": [0.5, 0.6, 0.55]}}}}}
    assert "| fam | cugro | 2 | 0.850 ± 0.071 | - | - | - | - | - |" in format_summary_table(partial)


def test_a_variant_run_alone_is_measured_against_another_benchmarks_finetune_and_oracle(tmp_path, capsys):
    """results-compare --against-references: a cugro-only run beside a benchmark of the baselines gets the
    margin over finetune paired by run and the gap closed from the means, as one benchmark of all three would."""
    from cugro_ros.core.evaluation.compare import against_references

    seeds = {"a": {"collect_seed": 0, "seed": 0}, "b": {"collect_seed": 0, "seed": 1},
             "c": {"collect_seed": 0, "seed": 2}}
    whole = {"a": _doc({"finetune": 0.5, "oracle": 0.9, "cugro": 0.8}),
             "b": _doc({"finetune": 0.7, "oracle": 1.1, "cugro": 1.1})}
    references = aggregate({k: _doc({m: v["methods"][m]["final_average"] for m in ("finetune", "oracle")})
                            for k, v in whole.items()}, {k: seeds[k] for k in "ab"})
    variant = aggregate({"b": _doc({"cugro": 1.1}), "a": _doc({"cugro": 0.8}), "c": _doc({"cugro": 0.3})}, seeds)
    doc = against_references(references, variant)
    together = aggregate(whole, {k: seeds[k] for k in "ab"})["comparisons"]["cugro"]
    assert doc["runs"] == ["a", "b"] and doc["unpaired"] == ["c"]
    assert doc["gap_closed"] == pytest.approx(together["gap_closed"])
    assert doc["ratio_to_oracle"] == pytest.approx(together["ratio_to_oracle"])
    assert doc["margin_over_finetune"]["values"] == pytest.approx(together["margin_over_finetune"]["values"])
    assert doc["oracle_above_finetune"] is True
    with pytest.raises(ValueError, match="references has no method 'finetune'"):
        against_references(variant, variant)
    (tmp_path / "references.json").write_text(json.dumps(references))
    (tmp_path / "variant.json").write_text(json.dumps(variant))
    assert cugro_main(["results-compare", str(tmp_path / "references.json"), str(tmp_path / "variant.json"),
                       "--against-references", "--json", str(tmp_path / "gap.json")]) == 0
    out = capsys.readouterr().out
    assert "gap closed 0.875 (95% [-0.713, 2.463])" in out and "left out: c" in out and "paired run(s)" not in out, out
    assert doc["gap_closed_ci95"] == pytest.approx(together["gap_closed_ci95"])
    assert json.loads((tmp_path / "gap.json").read_text())["gap_closed"] == pytest.approx(0.875)
    # the references lack finetune/oracle (e.g. the arguments swapped): named, exit 2
    assert cugro_main(["results-compare", str(tmp_path / "variant.json"), str(tmp_path / "variant.json"),
                       "--against-references"]) == 2
    assert "has no method 'finetune'" in capsys.readouterr().err


def test_a_summary_with_a_value_of_the_wrong_type_is_refused_naming_the_file(tmp_path, capsys):
    bad = tmp_path / "summary.json"
    bad.write_text(json.dumps({"families": {"x": {"seeds": [0], "tasks": [{}], "methods": {
        "cugro": {"final_average": ["high"], "mean_forgetting": [0.1], "backward_transfer": [0.0]}}}}}))
    assert cugro_main(["results-summary", "--summary", str(bad)]) == 2     # was a ValueError traceback
    assert f"{bad}: not a readable results summary" in capsys.readouterr().err


def test_the_budget_line_names_our_options_only_where_they_are_on():
    from cugro_ros.core.evaluation.aggregate import _budget

    base = {"behavior": {"epochs": 48.0, "steps": 1000, "ema": 0.0, "distill": False, "task_conditioned": True},
            "state": {"steps": 3000, "distill": False}, "critic": {"steps": 4000}, "replay": {"steps": 25}}
    assert _budget(base) == {"behavior.epochs": 48, "state.steps": 3000, "critic.steps": 4000, "replay.steps": 25,
                             "behavior.task_conditioned": True}
    on = {**base, "behavior": {**base["behavior"], "distill": True, "ema": 0.999, "newest_first_epochs": 48.0}}
    assert _budget(on)["behavior.distill"] is True and _budget(on)["behavior.ema"] == 0.999
    assert _budget(on)["behavior.newest_first_epochs"] == 48
    off, dropout = ({**base, "behavior": {**base["behavior"], "condition_dropout": p}} for p in (0.0, 0.2))
    assert "behavior.condition_dropout" not in _budget(off) and _budget(dropout)["behavior.condition_dropout"] == 0.2
    assert "replay.pseudo_ratio" not in _budget({**base, "replay": {"steps": 25, "pseudo_ratio": 1.0}})
    assert _budget({**base, "replay": {"steps": 25, "pseudo_ratio": 0.5}})["replay.pseudo_ratio"] == 0.5
    assert "state.distill" not in _budget(on)
    critic = {**base, "critic": {"steps": 16000, "warm_steps": None, "distill_lambda": 1.0}}
    assert "critic.warm_steps" not in _budget(critic) and "critic.distill_lambda" not in _budget(critic)
    warm = {**base, "critic": {"steps": 16000, "warm_steps": 4000, "distill_lambda": 4.0}}
    assert _budget(warm)["critic.warm_steps"] == 4000 and _budget(warm)["critic.distill_lambda"] == 4
