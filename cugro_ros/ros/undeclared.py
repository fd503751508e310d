"""Parameters a node was given but does not declare: refused at start-up, never silently ignored.

rclpy keeps every value of `--params-file FILE` and `-p name:=value` that applies to a node (its
"parameter overrides") and uses those the node declares; the rest stay unread, so `horizn: 50` left
the horizon at its default without a word. `check_undeclared(node, args)` runs once the node is built
(its publishers' and subscriptions' `qos_overrides.*` parameters declared too) and raises
`UndeclaredParameterError` naming the node, where the value came from (the parameter file that holds
it, or -p) and the nearest declared name.
"""

from __future__ import annotations

import difflib
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from rclpy.node import Node

from cugro_ros.core.profiles import ConfigError


class UndeclaredParameterError(ConfigError):
    """A parameter given to a node that the node has no parameter for."""


def check_undeclared(node: Node, args: Iterable[str] | None, skip_prefix: str | None = None) -> None:
    """Raise UndeclaredParameterError if `node` was given a parameter it has not declared (`skip_prefix`:
    names not judged yet). `args`: the node's command line (sys.argv when None), for the file names."""
    given = set(node._parameter_overrides)   # rclpy's own record of what FILE / -p gave this node
    unknown = sorted(name for name in given if not node.has_parameter(name)
                     and not (skip_prefix and name.startswith(skip_prefix)))
    if not unknown:
        return
    declared = set(node._parameters)
    files = {f: _keys_of(f) for f in _params_files(args)}
    problems = []
    for name in unknown:
        source = next((f"--params-file {f}" for f, keys in files.items() if name in keys), "-p")
        problems.append(f"unknown parameter '{name}' (from {source})" + _did_you_mean(name, declared))
    raise UndeclaredParameterError(f"node {node.get_fully_qualified_name()}: " + "; ".join(problems)
                                   + f" (its parameters: `ros2 param list {node.get_fully_qualified_name()}`)")


def _did_you_mean(name: str, declared: Iterable[str]) -> str:
    near = difflib.get_close_matches(name, sorted(declared), n=1, cutoff=0.6)
    return f"; did you mean '{near[0]}'?" if near else ""


def _params_files(args: Iterable[str] | None) -> list[str]:
    """The FILEs of every `--params-file FILE` among the node's arguments (sys.argv when None)."""
    args = list(sys.argv if args is None else args)
    return [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--params-file"]


def _keys_of(path: str) -> set[str]:
    """Every parameter name a ROS 2 parameter file sets, for any node (nested keys joined with dots)."""
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError):
        return set()
    keys: set[str] = set()

    def walk(section: Any) -> None:
        if isinstance(section, Mapping):
            for key, value in section.items():
                if key == "ros__parameters" and isinstance(value, Mapping):
                    keys.update(_flatten(value))
                else:
                    walk(value)

    walk(data)
    return keys


def _flatten(params: Mapping[str, Any], prefix: str = "") -> set[str]:
    out: set[str] = set()
    for key, value in params.items():
        name = f"{prefix}{key}"
        out |= _flatten(value, f"{name}.") if isinstance(value, Mapping) else {name}
    return out


# Declared by every rclpy node, or per endpoint once it exists (judged by the node itself at start-up).
_EVERY_NODE = {"use_sim_time", "start_type_description_service"}


def declared_parameters(executable: str) -> set[str]:
    """The names the node `executable` declares (from its parameter spec; no node is built)."""
    from cugro_ros.core.parameter_spec import parameter_specs
    from cugro_ros.runs.node_parameters import NODE_PARAMETERS

    return {s.name for s in parameter_specs(NODE_PARAMETERS[executable])} | _EVERY_NODE


def undeclared_in_profile(profile) -> list[str]:
    """One line per key of a pipeline profile's node sections that its node does not have, before anything
    starts (each node refuses it too: `check_undeclared`). `profile`: a runs.pipeline_profile.PipelineProfile."""
    from cugro_ros.runs.topology import NODE_SECTIONS, NODES

    problems = []
    for spec in NODES:
        declared = declared_parameters(spec.executable)
        for name in sorted(_flatten(profile.params(spec.key))):
            if name in declared or name.startswith("qos_overrides."):
                continue
            problems.append(f"{profile.path}: {'/'.join(NODE_SECTIONS[spec.key])}: unknown parameter '{name}' "
                            f"(node {spec.executable})" + _did_you_mean(name, declared))
    return problems
