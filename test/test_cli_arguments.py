"""Arguments every subcommand shares are refused as usage errors (exit 2, one line) before any work starts."""

from __future__ import annotations

import pytest

from cugro_ros.cli import main

# Each wrote for a while, then died on mkdir with FileExistsError / NotADirectoryError and a traceback.
OUT_COMMANDS = [
    ["train", "--config", "test", "unused.mcap"],
    ["collect", "--family", "pump_turbine", "--tasks", "1"],
    ["benchmark-continual", "--family", "pump_turbine", "--tasks", "2"],
    ["agent-benchmark", "--env", "Pendulum-v1"],
    ["pipeline"],
    ["pump-turbine", "study", "algorithms"],
]


@pytest.mark.parametrize("argv", OUT_COMMANDS, ids=lambda a: a[0] if a[0] != "pump-turbine" else "pump-turbine-study")
@pytest.mark.parametrize("inside", [False, True], ids=["the-file", "under-the-file"])
def test_an_output_directory_that_is_a_file_is_a_usage_error(argv, inside, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blocker = tmp_path / "results.txt"
    blocker.write_text("keep me\n")
    out = blocker / "run" if inside else blocker
    with pytest.raises(SystemExit) as stop:
        main([*argv, "--out", str(out)])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "argument --out: " in err and ("is a file, not a directory" in err or "has a file in its path" in err), err
    assert blocker.read_text() == "keep me\n" and sorted(p.name for p in tmp_path.iterdir()) == ["results.txt"]


def test_an_output_directory_that_does_not_exist_yet_is_fine():
    from cugro_ros.commands.arguments import output_dir

    assert output_dir("no/such/dir/yet") == "no/such/dir/yet"


@pytest.mark.parametrize("argv, flag", [
    (["collect", "--family", "pump_turbine", "--tasks", "1", "--out", "x", "--jobs", "0"], "--jobs"),
    (["replay", "f.mcap", "--ack-batch", "0"], "--ack-batch"),
])
def test_a_count_below_its_floor_is_a_usage_error(argv, flag, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2 and f"argument {flag}: 0 is not >= 1" in capsys.readouterr().err


# A negative seed was gymnasium's or numpy's traceback (collect --seed -1 after the header, tasks --sample-seed -1),
# or was taken and ran for minutes (benchmark-continual --seeds -1).
@pytest.mark.parametrize("argv, flag", [
    (["collect", "--family", "pump_turbine", "--tasks", "1", "--out", "x", "--seed", "-1"], "--seed"),
    (["collect", "--family", "pump_turbine", "--tasks", "1", "--out", "x", "--sample-seed", "-1"], "--sample-seed"),
    (["tasks", "halfcheetah_vel", "--sample-seed", "-1"], "--sample-seed"),
    (["benchmark-continual", "--family", "pump_turbine", "--out", "x", "--eval-seed", "-1"], "--eval-seed"),
    (["evaluate", "run", "--seed", "-1"], "--seed"),
    (["pump-turbine", "train", "ppo", "--seed", "-1"], "--seed"),
])
def test_a_negative_seed_is_a_usage_error(argv, flag, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2 and f"argument {flag}: -1 is not >= 0" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    ["benchmark-continual", "--family", "pump_turbine", "--tasks", "2", "--config", "test"],
    ["agent-benchmark", "--env", "Pendulum-v1"],
    ["pump-turbine", "study", "algorithms"],
], ids=["benchmark-continual", "agent-benchmark", "pump-turbine-study"])
def test_seed_lists_must_not_be_negative(argv, tmp_path, capsys):
    assert main([*argv, "--seeds", "0,-1", "--out", str(tmp_path / "b")]) == 2
    assert "--seeds must list distinct seeds >= 0, got '0,-1'" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


def test_a_sampled_sequence_needs_a_seed_of_at_least_zero():
    from cugro_ros.core.tasks import TaskSpecError, sample_tasks

    with pytest.raises(TaskSpecError, match="sample seed must be an integer >= 0"):
        sample_tasks("halfcheetah_vel", 2, seed=-1)
