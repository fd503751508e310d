"""Task sequence files (config/tasks_*.yaml) and the family generator: content and error messages."""

import pathlib

import pytest

from cugro_ros.core.task_sequence import family_sequence, load_task_file, parse_task_sequence, resolve_task_file
from cugro_ros.core.tasks import TaskSpecError, reference_tasks, sample_tasks

CONFIG = pathlib.Path(__file__).resolve().parents[1] / "config"


@pytest.mark.parametrize("family", ["halfcheetah_vel", "hopper_vel", "walker_params", "swimmer_dir", "ant_dir"])
def test_shipped_task_files_are_the_reference_lists(family):
    assert load_task_file(CONFIG / f"tasks_{family}.yaml") == reference_tasks(family)


def test_generator_form_and_overrides():
    assert parse_task_sequence({"family": "hopper_vel", "num_tasks": 3, "sample_seed": 4, "horizon": 50}) == \
        sample_tasks("hopper_vel", 3, 4, 50)
    specs = parse_task_sequence({"family": "halfcheetah_vel", "horizon": 9, "tasks": [
        {"params": {"goal_velocity": 0.5}}, {"params": {"goal_velocity": 1.0}, "horizon": 3, "index": 1}]})
    assert [(s.index, s.params["goal_velocity"], s.horizon) for s in specs] == [(0, 0.5, 9), (1, 1.0, 3)]
    assert family_sequence("swimmer_dir", 2) == reference_tasks("swimmer_dir", 2)


@pytest.mark.parametrize("data, match", [
    ([1, 2], "must be a mapping"),
    ({"family": "halfcheetah_vel", "bogus": 1}, r"unknown top-level key\(s\) \['bogus'\]"),
    ({"tasks": []}, "non-empty list"),
    ({"tasks": [{"params": {"goal_velocity": 0.5}}]}, r"tasks\[0\] has no 'family'"),
    ({"family": "halfcheetah_vel", "tasks": [{"params": {"goal_velocity": 0.5}}, {"params": {"goal_velocity": 3.0}}]},
     r"tasks\[1\]: params.goal_velocity=3.0 is out of range"),
    ({"family": "halfcheetah_vel", "tasks": [{"index": 4, "params": {"goal_velocity": 0.5}}]},
     r"tasks\[0\].index is 4"),
    ({"family": "halfcheetah_vel", "tasks": [{"params": {}, "speed": 1}]}, r"unknown field\(s\) \['speed'\]"),
    ({"family": "halfcheetah_vel", "num_tasks": 9}, "5 reference tasks"),
    ({"family": "halfcheetah_vel", "sample_seed": 1}, "num_tasks is required"),
    ({"family": "halfcheetah_vel", "horizon": 0}, "horizon must be an integer >= 1"),
    ({"family": "cartpole"}, "unknown task family 'cartpole'"),
    # a hostile count: the simulator built 1e8 specs until it was killed at 24 GB
    ({"family": "halfcheetah_vel", "num_tasks": 10**8, "sample_seed": 1}, r"integer in \[1, 10000\]"),
])
def test_bad_task_files_name_the_entry(data, match):
    with pytest.raises(TaskSpecError, match=match):
        parse_task_sequence(data, "task file 'x.yaml'")


def test_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("family: [unclosed\n")
    with pytest.raises(TaskSpecError, match="broken.yaml' is not valid YAML"):
        load_task_file(bad)
    with pytest.raises(TaskSpecError, match="cannot read task file"):
        load_task_file(tmp_path / "absent.yaml")
    with pytest.raises(TaskSpecError, match="'absent.yaml' not found; looked in"):
        resolve_task_file("absent.yaml", [tmp_path])
    assert resolve_task_file("tasks_hopper_vel.yaml", [tmp_path, CONFIG]) == str(CONFIG / "tasks_hopper_vel.yaml")
