"""`cugro benchmark-continual` end to end at the `test` profile on reused datasets."""

import json

import torch

from cugro_ros.cli import main as cugro_main
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.data import write_dataset
from cugro_ros.core.tasks import reference_tasks

torch.set_num_threads(1)


def test_benchmark_runs_every_method_on_the_same_sequence(tmp_path, capsys):
    data = tmp_path / "data"
    data.mkdir()
    for i, s in enumerate(reference_tasks("halfcheetah_vel", 2, horizon=40)):
        write_dataset(data / f"t{i}.mcap", scripted_dataset(s, 200, seed=i))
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
