"""One source per node parameter: each node declares exactly its spec (runs/node_parameters.py), with the
spec's description, range, read-only flag and constraints, and the tables of docs/interfaces.md are the
specs' (`cugro parameter-tables`), as the README's results table is its summary's."""

from __future__ import annotations

import dataclasses
import importlib

import pytest
from helpers import ROOT
from rclpy.parameter import Parameter

from cugro_ros.cli import main as cugro_main
from cugro_ros.core.parameter_spec import (
    ConfigError,
    InEffect,
    check_value,
    markdown_table,
    param,
    parameter_specs,
    values_from,
)
from cugro_ros.runs.node_parameters import NODE_PARAMETERS

PAGE = ROOT / "docs" / "interfaces.md"
NODE_CLASSES = {"simulator": "SimulatorNode", "collector": "CollectorNode", "recorder": "RecorderNode",
                "learner": "LearnerNode", "policy": "PolicyNode", "robot_recorder": "RobotRecorderNode"}
ROS_OWN = {"use_sim_time", "start_type_description_service"}


def test_the_docs_tables_are_the_specs_and_a_stale_one_is_found(tmp_path):
    assert cugro_main(["parameter-tables", "--docs", str(PAGE), "--check"]) == 0, \
        "run `cugro parameter-tables --docs docs/interfaces.md`"
    stale = tmp_path / "interfaces.md"
    stale.write_text(PAGE.read_text().replace("| `rate_hz` | double | `50.0` |", "| `rate_hz` | double | `60.0` |"))
    assert cugro_main(["parameter-tables", "--docs", str(stale), "--check"]) == 1
    assert cugro_main(["parameter-tables", "--docs", str(stale)]) == 0
    assert stale.read_text() == PAGE.read_text()
    (tmp_path / "nomarkers.md").write_text("# no tables\n")
    assert cugro_main(["parameter-tables", "--docs", str(tmp_path / "nomarkers.md")]) == 2


def _declared(node) -> dict[str, tuple]:
    """Each parameter the node declared (not ROS's own): its value, description, read-only flag, constraints
    and range, as `ros2 param describe` shows them."""
    out = {}
    for name in node._parameters:
        if name in ROS_OWN or name.startswith("qos_overrides."):
            continue
        d = node.describe_parameter(name)
        ranges = [(r.from_value, r.to_value) for r in (*d.integer_range, *d.floating_point_range)]
        value = node.get_parameter(name).value
        out[name] = (tuple(value) if isinstance(value, list) else value, d.description, d.read_only,
                     d.additional_constraints, ranges[0] if ranges else None)
    return out


def _expected(spec) -> dict[str, tuple]:
    return {s.name: (s.default, s.description, s.read_only, s.constraints,
                     None if s.bounds is None else tuple(type(s.default)(b) for b in s.bounds))
            for s in parameter_specs(spec)}


@pytest.mark.parametrize("executable", list(NODE_PARAMETERS))
def test_each_node_declares_exactly_its_spec(executable, rclpy_context, tmp_path):
    module = importlib.import_module(f"cugro_ros.ros.nodes.{executable}")
    robot = {"io_mapping": str(tmp_path / "io.yaml"), "task_file": str(tmp_path / "arm.yaml"),
             "output_dir": str(tmp_path / "datasets")}
    (tmp_path / "io.yaml").write_text(
        "observation: [{topic: /q, type: std_msgs/msg/Float64MultiArray, size: 2}]\n"
        "action: {topic: /u, type: std_msgs/msg/Float64MultiArray, size: 1}\n"
        "reward: {topic: /r, type: std_msgs/msg/Float64}\n")
    (tmp_path / "arm.yaml").write_text("family: {name: arm, observation_size: 2, action_low: [-1], action_high: [1]}\n"
                                       "tasks: [{params: {}}]\n")
    given = {"recorder": {"output_dir": str(tmp_path / "datasets")}, "robot_recorder": robot,
             "learner": {"checkpoint_dir": str(tmp_path / "ckpt"), "config": "test"}}.get(executable, {})
    node = getattr(module, NODE_CLASSES[executable])(
        context=rclpy_context, parameter_overrides=[Parameter(k, value=v) for k, v in given.items()])
    try:
        declared = _declared(node)
    finally:
        node.destroy_node()
    expected = _expected(NODE_PARAMETERS[executable])
    for name, value in given.items():
        expected[name] = (value, *expected[name][1:])
    assert sorted(declared) == sorted(expected), f"{executable}: declared vs spec"
    for name in expected:
        assert declared[name] == expected[name], f"{executable}.{name}"


@dataclasses.dataclass(frozen=True)
class _Spec:
    mode: str = param("a", "the mode", choices=("a", "b"))
    rate: float = param(1.0, "a rate", bounds=(0.5, 2.0), read_only=True)
    names: tuple[str, ...] = param(("x",), "some names")


def test_a_spec_judges_values_as_the_descriptors_do():
    specs = {s.name: s for s in parameter_specs(_Spec)}
    for name, value, error in (("mode", "c", r"mode must be one of \['a', 'b'\], got 'c'"),
                               ("rate", 3.0, r"rate must be in \[0.5, 2\], got 3.0"),
                               ("rate", 1, "rate must be a double, got 1"),     # rclpy refuses an int for a double
                               ("rate", float("nan"), "rate must be in"),
                               ("names", ("x", 1), "names must be a string array")):
        with pytest.raises(ConfigError, match=error):
            check_value(specs[name], value)
    assert values_from(_Spec, {"names": ["y", "z"], "other": 1}, "f.yaml").names == ("y", "z")
    with pytest.raises(ConfigError, match=r"^f.yaml: mode must be one of"):
        values_from(_Spec, {"mode": "c"}, "f.yaml")
    with pytest.raises(TypeError, match="bounds"):
        param(1.0, "x", bounds=(0, 1))
    table = markdown_table(_Spec)
    assert "| `mode` | string | `a` | `a` \\| `b` | the mode |" in table
    assert "| `rate` | double | `1.0` | [0.5, 2.0]; read-only | a rate |" in table


@dataclasses.dataclass(frozen=True)
class _Echo:
    topic: str = param("chatter", "the topic", read_only=True)
    rate_hz: float = param(10.0, "messages per second", bounds=(0.1, 1000.0))
    style: str = param("plain", "how a message is printed", choices=("plain", "json"))
    extra: tuple[str, ...] = param((), "more topics")
    shown: str = param("", "what style and rate put in effect")


def _check_echo(p: _Echo, changed: frozenset[str]):
    if p.style == "json" and p.rate_hz > 100.0:
        raise ConfigError(f"rate_hz {p.rate_hz:g} is too fast for style json (at most 100)")
    return InEffect({"shown": f"{p.style}@{p.rate_hz:g}"}, len(p.extra))


def test_spec_parameters_judge_start_up_and_set_alike_and_show_what_is_in_effect(rclpy_context):
    from rclpy.node import Node

    from cugro_ros.ros.parameters import SpecParameters

    applied = []
    node = Node("echo", context=rclpy_context, parameter_overrides=[Parameter("rate_hz", value=50.0)])
    try:
        params = SpecParameters(node, _Echo, _check_echo, apply=lambda old, new, derived, names: applied.append(names))
        assert params.values.rate_hz == 50.0 and node.get_parameter("shown").value == "plain@50"
        assert node.get_parameter("extra").value == []          # an empty string array is set, not "not set"
        assert node.describe_parameter("style").additional_constraints == "plain | json"
        refused = node.set_parameters_atomically([Parameter("style", value="json"), Parameter("rate_hz", value=500.0)])
        assert not refused.successful and refused.reason == "rate_hz 500 is too fast for style json (at most 100)"
        assert node.get_parameter("style").value == "plain" and applied == []              # nothing changed
        assert not node.set_parameters([Parameter("style", value="xml")])[0].successful    # the spec's choices
        assert not node.set_parameters([Parameter("rate_hz", value=0.0)])[0].successful    # rclpy's range
        assert not node.set_parameters([Parameter("topic", value="x")])[0].successful      # read-only
        assert node.set_parameters([Parameter("style", value="json")])[0].successful
        assert node.get_parameter("shown").value == "json@50" and applied == [frozenset({"style", "shown"})]
        assert params.record(extra=("a", "b")) and params.values.extra == ("a", "b") and len(applied) == 1
    finally:
        node.destroy_node()
    node = Node("echo", context=rclpy_context, parameter_overrides=[Parameter("style", value="json"),
                                                                    Parameter("rate_hz", value=500.0)])
    try:
        with pytest.raises(ConfigError, match=r"^rate_hz 500 is too fast for style json"):   # the same check
            SpecParameters(node, _Echo, _check_echo)
    finally:
        node.destroy_node()
