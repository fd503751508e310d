"""A node's parameters, each declared once: the fields of one frozen dataclass, each field a `param(...)`
with its default (which gives the type), one-line description, range, read-only flag and choices.

    @dataclasses.dataclass(frozen=True)
    class EchoParams:
        topic: str = param("chatter", "the topic to echo", read_only=True)
        rate_hz: float = param(10.0, "messages per second", bounds=(0.1, 1000.0))
        style: str = param("plain", "how a message is printed", choices=("plain", "json"))
        topics: tuple[str, ...] = param((), "more topics to echo (a string array)")

ROS-free, so that commands, profile checks and the docs generator read it without rclpy:

- ros/parameters.py declares a node's parameters from it (ParameterDescriptor: description, read-only,
  the range; the choices as `additional_constraints`) and judges start-up values and set requests alike;
- `check_values` is the spec's own judgement of a set of values (type, range, choices), the same rules
  as the descriptors, for values that never pass through rclpy (a pipeline profile's node section);
- `markdown_table` is the docs' table of a node's parameters (docs/interfaces.md, `cugro parameter-tables`).

A type is the default's: bool, int, float (a ROS double: an int value is refused, as rclpy refuses
it), str, or a tuple of str (a ROS string array).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, Generic, TypeVar

from cugro_ros.core.profiles import ConfigError

D = TypeVar("D")

# ROS 2 parameter type names (as `ros2 param describe` prints them) of the default's Python type.
_KINDS = {bool: "bool", int: "integer", float: "double", str: "string"}


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One parameter: what ros/parameters.py declares and the docs table shows."""

    name: str
    default: Any
    description: str
    bounds: tuple[int, int] | tuple[float, float] | None = None
    read_only: bool = False
    choices: tuple[str, ...] | None = None
    constraint: str = ""     # a rule beyond the range and the choices, in words (the node's check enforces it)

    @property
    def kind(self) -> str:
        """bool, integer, double, string or string_array."""
        return "string_array" if isinstance(self.default, tuple) else _KINDS[type(self.default)]

    @property
    def constraints(self) -> str:
        """The descriptor's `additional_constraints`: the choices, then the rule in words."""
        choices = " | ".join(c if c else "''" for c in self.choices) if self.choices is not None else ""
        return "; ".join(text for text in (choices, self.constraint) if text)


def param(default: Any, description: str, *, bounds: tuple[int, int] | tuple[float, float] | None = None,
          read_only: bool = False, choices: tuple[str, ...] | None = None, constraint: str = "") -> Any:
    """A dataclass field that is a node parameter (see the module docstring)."""
    if type(default) not in (*_KINDS, tuple) or (isinstance(default, tuple)
                                                  and not all(isinstance(v, str) for v in default)):
        raise TypeError(f"a parameter's default is a bool, int, float, str or tuple of str, got {default!r}")
    if bounds is not None and not all(isinstance(b, type(default)) for b in bounds):
        raise TypeError(f"bounds {bounds} must be of the default's type ({type(default).__name__})")
    spec = ParamSpec("", default, description, bounds, read_only, tuple(choices) if choices is not None else None,
                     constraint)
    return dataclasses.field(default=default, metadata={"parameter": spec})


def parameter_specs(cls: type) -> tuple[ParamSpec, ...]:
    """The parameters of a spec dataclass, in field order; TypeError for a field that is not a `param`."""
    specs = []
    for f in dataclasses.fields(cls):
        spec = f.metadata.get("parameter")
        if spec is None:
            raise TypeError(f"{cls.__name__}.{f.name} is not declared with param(...)")
        specs.append(dataclasses.replace(spec, name=f.name))
    return tuple(specs)


def changed_from_defaults(values: Any) -> frozenset[str]:
    """The names whose value is not the spec's default: what a start-up gave, for a check's `changed`."""
    return frozenset(s.name for s in parameter_specs(type(values)) if getattr(values, s.name) != s.default)


def check_value(spec: ParamSpec, value: Any) -> None:
    """ConfigError naming the parameter if `value` is not of its type, in its range, among its choices."""
    if spec.kind == "string_array":
        ok = isinstance(value, tuple) and all(isinstance(v, str) for v in value)
    else:
        ok = type(value) is type(spec.default)     # bool is not an int, an int is not a double (as in rclpy)
    if not ok:
        raise ConfigError(f"{spec.name} must be a {spec.kind.replace('_', ' ')}, got {value!r}")
    if spec.bounds is not None:
        lo, hi = spec.bounds
        if not (lo <= value <= hi) or (isinstance(value, float) and not math.isfinite(value)):
            raise ConfigError(f"{spec.name} must be in [{lo:g}, {hi:g}], got {value!r}")
    if spec.choices is not None and value not in spec.choices:
        raise ConfigError(f"{spec.name} must be one of {list(spec.choices)}, got {value!r}")


def check_values(values: Any) -> None:
    """`check_value` for every parameter of a spec dataclass instance."""
    for spec in parameter_specs(type(values)):
        check_value(spec, getattr(values, spec.name))


def values_from(cls: type, given: Mapping[str, Any], source: str) -> Any:
    """The spec `cls` with the values of `given` (e.g. a parameter file's `ros__parameters`; a list is a
    string array), each checked as the node's descriptors would; ConfigError naming `source` and the key.
    Keys `cls` does not have are left out (undeclared.py judges those)."""
    specs = {s.name: s for s in parameter_specs(cls)}
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in given.items() if k in specs}
    try:
        for name, value in kwargs.items():
            check_value(specs[name], value)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    return cls(**kwargs)


@dataclasses.dataclass(frozen=True)
class InEffect(Generic[D]):
    """What a node's check returns when a request puts other parameters' values in effect too (the
    simulator's `family` once `task_file` is set): `values` are set in the same request, so that every
    parameter shows what is in effect, and `derived` is the check's result as usual."""

    values: Mapping[str, Any]
    derived: D


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _shown(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return "[" + ", ".join(f"'{v}'" for v in value) + "]"
    if isinstance(value, str):
        return f"'{value}'" if value == "" or value.strip() != value else value
    return f"{value:g}" if isinstance(value, float) and abs(value) >= 1e6 else repr(value)


def markdown_table(cls: type) -> str:
    """The docs' table of the parameters of spec `cls`: one row each, in declaration order."""
    rows = ["| parameter | type | default | valid values | description |",
            "|-----------|------|---------|--------------|-------------|"]
    for s in parameter_specs(cls):
        valid = []
        if s.bounds is not None:
            lo, hi = s.bounds
            valid.append(f"[{_shown(lo)}, {_shown(hi)}]")
        if s.choices is not None:
            valid.append(" \\| ".join(f"`{_shown(c)}`" for c in s.choices))
        if s.constraint:
            valid.append(_cell(s.constraint))
        if s.read_only:
            valid.append("read-only")
        rows.append(f"| `{s.name}` | {s.kind.replace('_', ' ')} | `{_shown(s.default)}` | {'; '.join(valid)} | "
                    f"{_cell(s.description)} |")
    return "\n".join(rows)
