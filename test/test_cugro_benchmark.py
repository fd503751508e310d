"""`cugro benchmark-continual` end to end at the `test` profile on reused datasets."""

import json

import torch

from cugro_ros.cli import main as cugro_main
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.data import write_dataset
from cugro_ros.core.tasks import reference_tasks

torch.set_num_threads(1)


def _scripted_datasets(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    for i, s in enumerate(reference_tasks("halfcheetah_vel", 2, horizon=40)):
        write_dataset(data / f"t{i}.mcap", scripted_dataset(s, 200, seed=i))
    return data


def test_benchmark_runs_every_method_on_the_same_sequence(tmp_path, capsys):
    data = _scripted_datasets(tmp_path)
    out = tmp_path / "bench"
    args = ["benchmark-continual", "--family", "halfcheetah_vel", "--tasks", "2", "--config", "test",
            "--methods", "cugro,multitask", "--datasets", str(data), "--out", str(out), "--episodes", "1",
            "--quiet"]
    assert cugro_main(args) == 0
    printed = capsys.readouterr().out
    doc = json.loads((out / "results.json").read_text())
    assert doc["format"] == "cugro-results" and doc["family"] == "halfcheetah_vel"
    assert list(doc["methods"]) == ["cugro", "multitask"]
    assert [t["params"]["goal_velocity"] for t in doc["tasks"]] == [0.075, 0.45]
    for name, m in doc["methods"].items():
        assert len(m["returns"]) == 2 and len(m["final_scores"]) == 2 and m["final_average"] is not None
        assert name in printed
    assert doc["methods"]["multitask"]["returns"][0] == [None, None]           # one stage only
    assert doc["methods"]["cugro"]["mean_forgetting"] is not None
    for png in ("scores_cugro.png", "scores_multitask.png", "final_scores.png"):
        assert (out / png).is_file()
    assert (out / "cugro" / "task_01").is_dir() and (out / "multitask" / "task_01").is_dir()
    # re-running resumes: nothing is retrained or re-evaluated, the results are the same
    before = {k: v["returns"] for k, v in doc["methods"].items()}
    assert cugro_main(args) == 0
    again = json.loads((out / "results.json").read_text())
    assert {k: v["returns"] for k, v in again["methods"].items()} == before


def test_several_seeds_give_per_run_results_an_aggregate_and_the_summary(tmp_path, capsys):
    from cugro_ros.core.cugro.checkpoint import read_manifest

    data = _scripted_datasets(tmp_path)
    out = tmp_path / "bench"
    summary = tmp_path / "summary.json"
    args = ["benchmark-continual", "--family", "halfcheetah_vel", "--tasks", "2", "--config", "test",
            "--set", "behavior.task_conditioned=true", "--methods", "finetune,cugro_paper", "--datasets", str(data),
            "--out", str(out), "--episodes", "1", "--eval-seed", "5000", "--seeds", "3,4", "--summary", str(summary),
            "--quiet"]
    assert cugro_main(args) == 0
    printed = capsys.readouterr().out
    runs = {s: json.loads((out / "collect_0" / f"seed_{s}" / "results.json").read_text()) for s in (3, 4)}
    for s, doc in runs.items():
        assert doc["config"]["seed"] == s and doc["evaluation"] == {"episodes": 1, "seed": 5000}
        assert list(doc["methods"]) == ["finetune", "cugro_paper"]
    # cugro_paper is cugro with mu(a | s), whatever the profile says; its checkpoints record that
    manifest = read_manifest(out / "collect_0" / "seed_3" / "cugro_paper" / "task_01")
    assert manifest["config"]["behavior"]["task_conditioned"] is False
    agg = json.loads((out / "aggregate.json").read_text())
    assert [r["seed"] for r in agg["runs"]] == [3, 4]
    for name in ("finetune", "cugro_paper"):
        values = [runs[s]["methods"][name]["final_average"] for s in (3, 4)]
        fa = agg["methods"][name]["final_average"]
        assert fa["values"] == values and abs(fa["mean"] - sum(values) / 2) < 1e-12
        assert fa["n"] == 2 and fa["ci95"][0] <= fa["mean"] <= fa["ci95"][1]
    margin = agg["comparisons"]["cugro_paper"]["margin_over_finetune"]
    assert abs(margin["mean"] - (agg["methods"]["cugro_paper"]["final_average"]["mean"]
                                 - agg["methods"]["finetune"]["final_average"]["mean"])) < 1e-12
    for png in ("final_scores.png", "scores_finetune.png", "scores_cugro_paper.png"):
        assert (out / png).is_file()
    assert "cugro_paper - finetune" in printed
    doc = json.loads(summary.read_text())
    entry = doc["families"]["halfcheetah_vel"]
    assert entry["seeds"] == [3, 4] and entry["collect_seeds"] == [0, 0]
    assert entry["methods"]["finetune"]["final_average"] == agg["methods"]["finetune"]["final_average"]["values"]
    assert set(entry["methods"]["cugro_paper"]) == {"final_average", "mean_forgetting", "backward_transfer",
                                                                "learned_average"}
    # resuming trains and evaluates nothing again; --aggregate-only reads what is on disk
    mtime = (out / "collect_0" / "seed_4" / "finetune" / "task_01" / "manifest.json").stat().st_mtime_ns
    assert cugro_main(args) == 0
    assert cugro_main([*args, "--aggregate-only", "--seeds", "3,4,5"]) == 0
    assert (out / "collect_0" / "seed_4" / "finetune" / "task_01" / "manifest.json").stat().st_mtime_ns == mtime
    assert [r["seed"] for r in json.loads((out / "aggregate.json").read_text())["runs"]] == [3, 4]
    assert not (out / "collect_0" / "seed_5").exists()


def test_bad_seed_lists_are_refused_with_the_flag_named(tmp_path, capsys):
    base = ["benchmark-continual", "--config", "test", "--out", str(tmp_path / "b"), "--quiet"]
    assert cugro_main([*base, "--seeds", "0,x"]) == 2
    assert "--seeds must be comma-separated integers" in capsys.readouterr().err
    assert cugro_main([*base, "--seeds", "1,1"]) == 2
    assert "--seeds must list distinct seeds >= 0" in capsys.readouterr().err
    assert cugro_main([*base, "--summary", str(tmp_path / "s.json")]) == 2
    assert "need --seeds" in capsys.readouterr().err


def test_one_method_per_run_keeps_the_other_methods_of_the_same_run(tmp_path, capsys):
    # one process per method into one run directory (as on a 2-core machine): the second must not drop the first
    data = _scripted_datasets(tmp_path)
    out = tmp_path / "bench"
    base = ["benchmark-continual", "--family", "halfcheetah_vel", "--tasks", "2", "--config", "test",
            "--datasets", str(data), "--out", str(out), "--episodes", "1", "--eval-seed", "700"]
    assert cugro_main([*base, "--methods", "finetune", "--quiet"]) == 0
    first = json.loads((out / "results.json").read_text())["methods"]["finetune"]
    assert cugro_main([*base, "--methods", "oracle", "--quiet"]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert list(doc["methods"]) == ["finetune", "oracle"] and doc["methods"]["finetune"] == first
    assert "finetune" in (out / "table.txt").read_text() and "oracle" in (out / "table.txt").read_text()
    capsys.readouterr()
    # another evaluation is another run: the earlier methods are not mixed in, and the log says so
    other = [a if a != "700" else "701" for a in base]
    assert cugro_main([*other, "--methods", "oracle"]) == 0
    printed = capsys.readouterr()
    assert "method(s) finetune ran with a different config, evaluation; not kept" in printed.out + printed.err
    doc = json.loads((out / "results.json").read_text())
    assert list(doc["methods"]) == ["oracle"] and doc["evaluation"]["seed"] == 701
    assert (out / "finetune" / "results.json").is_file()
