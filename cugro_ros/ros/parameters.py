"""A node's ROS parameters, declared from its spec (core/parameter_spec.py), with one check for the
start-up values and every set request.

    # ROS-free (runs/ or core/), so that commands and the docs generator read it without rclpy:
    @dataclasses.dataclass(frozen=True)
    class EchoParams:
        topic: str = param("chatter", "the topic to echo", read_only=True)
        rate_hz: float = param(10.0, "messages per second", bounds=(0.1, 1000.0))
        style: str = param("plain", "how a message is printed", choices=("plain", "json"))

    def check_echo(p: EchoParams, changed: frozenset[str]) -> str:    # raise ConfigError to refuse
        if p.style == "json" and p.rate_hz > 100.0:
            raise ConfigError(f"rate_hz {p.rate_hz} is too fast for style json (at most 100)")
        return f"{p.topic} at {p.rate_hz:g} Hz"                  # derived: what the node acts on

    # The node:
    class EchoNode(Node):
        def __init__(self):
            super().__init__("echo")
            self.params = SpecParameters(self, EchoParams, check_echo, apply=self._on_params)
            self.timer = self.create_timer(1.0 / self.params.values.rate_hz, self._tick)

        def _on_params(self, old: EchoParams, new: EchoParams, derived: str, names: frozenset[str]) -> None:
            if new.rate_hz != old.rate_hz:
                self.timer.timer_period_ns = int(1e9 / new.rate_hz)

`SpecParameters(node, spec, check, apply)`:

- declares every field with a ParameterDescriptor (description, read_only, an integer or floating-point
  range from `bounds`, `additional_constraints` from `choices`/`constraint`): `ros2 param describe`
  shows it, and rclpy refuses a value out of range or of another type, from `-p`/`--params-file`
  (run_node prints one line, exit 1) and from `ros2 param set`;
- refuses a parameter the node was given but has no field for (undeclared.check_undeclared);
- judges the start-up values and every set request with the same function: the spec's own rules
  (`check_values`: the choices), then `check(values, changed)`. `changed` names the request's
  parameters; at start-up, those whose value is not the default. A ConfigError (TypeError, ValueError)
  refuses: at start-up it propagates out of the constructor, at run time the request is refused with
  its message and nothing changes. A request is judged as a whole, whatever its size;
- `check` may return `InEffect(values, derived)`: those parameters are set too, in the same request
  (at start-up: right after declaring), so that each one shows what is in effect;
- after an accepted request `values` and `derived` are the new ones, then `apply(old, new, derived,
  names)` runs (`names`: the parameters the request set, InEffect's included);
- `record(**values)` sets parameters to what the node itself put in effect (the checkpoint a hot reload
  switched to), without judging them.

It owns the node's pre-set callback (it judges there, before rclpy's descriptor checks, so that
InEffect's values join the request); a node adds no pre-set callback of its own.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any, Generic, TypeVar

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from cugro_ros.core.parameter_spec import InEffect, ParamSpec, check_value, parameter_specs
from cugro_ros.ros.undeclared import check_undeclared

P = TypeVar("P")    # the node's spec dataclass
D = TypeVar("D")    # what its check derives from the values

_TYPES = {"bool": Parameter.Type.BOOL, "integer": Parameter.Type.INTEGER, "double": Parameter.Type.DOUBLE,
          "string": Parameter.Type.STRING, "string_array": Parameter.Type.STRING_ARRAY}
# What refuses a request: a check's ConfigError (a ValueError), and a TypeError or ValueError of a value
# no check foresaw, which is still a refusal with its reason rather than an exception in the executor.
REFUSALS = (ValueError, TypeError)


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    desc = ParameterDescriptor(name=spec.name, description=spec.description, read_only=spec.read_only,
                               additional_constraints=spec.constraints)
    if spec.bounds is not None:
        lo, hi = spec.bounds
        if spec.kind == "integer":
            desc.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return desc


@dataclasses.dataclass
class _Judged:
    """A request's outcome, from the pre-set callback to the on-set and post-set ones."""

    request: list[Parameter]      # its Parameter objects: rclpy passes the same ones from callback to callback
    refusal: str | None = None
    new: Any = None
    derived: Any = None

    def judges(self, params: list[Parameter]) -> bool:
        return len(params) == len(self.request) and all(a is b for a, b in zip(params, self.request, strict=True))


class ParameterBinding(Generic[P, D]):
    """Declaration and the three set callbacks, under `SpecParameters`."""

    def __init__(self, node: Node, values_type: type[P], specs: Sequence[ParamSpec]):
        self._node = node
        self._specs = {s.name: s for s in specs}
        self.values: P = values_type(**{s.name: self._declare(s) for s in specs})
        self.derived: D | None = None
        # A misspelt key is refused before the node does anything with the defaults it would run on instead;
        # `qos_overrides.*` exist only once the publishers and subscriptions do (run_node checks those).
        check_undeclared(node, None, skip_prefix="qos_overrides.")
        self._check: Callable[[P, frozenset[str]], Any] | None = None
        self._apply: Callable[[P, P, Any, frozenset[str]], None] | None = None
        self._judged: _Judged | None = None
        self._recording = False

    def _declare(self, spec: ParamSpec) -> Any:
        if spec.kind != "string_array":
            return self._node.declare_parameter(spec.name, spec.default, descriptor(spec)).value
        if spec.default:
            return tuple(self._node.declare_parameter(spec.name, list(spec.default), descriptor(spec)).value)
        # [] has no type of its own: declared by type, a parameter given no value stays "not set" for
        # `ros2 param get`, so it is set to [] at once (read-only would refuse that: so none is).
        declared = self._node.declare_parameter(spec.name, Parameter.Type.STRING_ARRAY, descriptor(spec))
        if declared.type_ == Parameter.Type.NOT_SET or declared.value is None:
            if spec.read_only:
                raise TypeError(f"{spec.name}: an empty string array cannot be read-only (it could not be set)")
            self._node.set_parameters([self._parameter(spec.name, ())])
            return ()
        return tuple(declared.value)

    def _parameter(self, name: str, value: Any) -> Parameter:
        kind = self._specs[name].kind
        return Parameter(name, _TYPES[kind], list(value) if kind == "string_array" else value)

    def _judge(self, new: P, changed: frozenset[str]) -> tuple[P, Any]:
        """The values in effect and what the check derives; raises a REFUSALS exception to refuse."""
        for name in changed:
            check_value(self._specs[name], getattr(new, name))
        derived = self._check(new, changed) if self._check is not None else None
        if isinstance(derived, InEffect):
            overruled = sorted(k for k, v in derived.values.items() if k in changed and v != getattr(new, k))
            if overruled:   # a check refuses a requested value, it does not replace it
                raise TypeError(f"the check put other values in effect for {overruled}, which the request sets")
            new, derived = dataclasses.replace(new, **derived.values), derived.derived
        return new, derived

    def _watch(self, check: Callable[[P, frozenset[str]], Any] | None,
               apply: Callable[[P, P, Any, frozenset[str]], None] | None) -> None:
        self._check, self._apply = check, apply
        self._node.add_pre_set_parameters_callback(self._pre_set)
        self._node.add_on_set_parameters_callback(self._on_set)
        self._node.add_post_set_parameters_callback(self._post_set)

    def record(self, **values: Any) -> bool:
        """Set parameters to what the node put in effect itself, unjudged; whether rclpy took them."""
        self._recording = True
        try:
            result = self._node.set_parameters_atomically([self._parameter(k, v) for k, v in values.items()])
        finally:
            self._recording = False
        return result.successful

    def _changes(self, params: list[Parameter]) -> dict[str, Any]:
        return {p.name: tuple(p.value or ()) if self._specs[p.name].kind == "string_array" else p.value
                for p in params if p.name in self._specs}

    def _judge_request(self, params: list[Parameter]) -> tuple[_Judged, list[Parameter]]:
        changes = self._changes(params)
        try:
            requested = dataclasses.replace(self.values, **changes)
            new, derived = self._judge(requested, frozenset(changes))
        except REFUSALS as exc:
            return _Judged(params, refusal=str(exc)), params
        shown = [self._parameter(k, getattr(new, k)) for k in self._specs
                 if k not in changes and getattr(new, k) != getattr(self.values, k)]
        params = [*params, *shown]
        return _Judged(params, new=new, derived=derived), params

    def _pre_set(self, params: list[Parameter]) -> list[Parameter]:
        self._judged = None
        if self._recording or not self._changes(params):
            return params
        self._judged, params = self._judge_request(params)
        return params

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        if self._recording or not self._changes(params):
            return SetParametersResult(successful=True)
        if self._judged is None or not self._judged.judges(params):   # (a request that skipped the pre-set)
            self._judged = self._judge_request(params)[0]
        if self._judged.refusal is not None:
            return SetParametersResult(successful=False, reason=self._judged.refusal)
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        if self._recording:
            self.values = dataclasses.replace(self.values, **self._changes(params))
            return
        judged, self._judged = self._judged, None
        if judged is None or judged.refusal is not None or not judged.judges(params):
            return
        old, self.values, self.derived = self.values, judged.new, judged.derived
        if self._apply is not None:
            self._apply(old, self.values, self.derived, frozenset(p.name for p in params))


class SpecParameters(ParameterBinding[P, D]):
    """A node's parameters from its spec dataclass, judged by `check` at start-up and at every set (see the
    module docstring)."""

    def __init__(self, node: Node, spec: type[P], check: Callable[[P, frozenset[str]], Any] | None = None,
                 apply: Callable[[P, P, Any, frozenset[str]], None] | None = None, *, judge_now: bool = True):
        """`judge_now=False`: the values are declared, and judged only when the node calls `start()` (the policy
        makes its endpoints first, so that DDS discovery runs while its check loads the checkpoint)."""
        self._spec_list = parameter_specs(spec)
        super().__init__(node, spec, self._spec_list)
        self._check, self._apply_later = check, apply
        if judge_now:
            self.start()

    def start(self) -> None:
        """Judge the start-up values (a refusal raises), set what the check puts in effect, then watch sets."""
        specs, check, apply = self._spec_list, self._check, self._apply_later
        changed = frozenset(s.name for s in specs if getattr(self.values, s.name) != s.default)
        values, self.derived = self._judge(self.values, changed)     # a refusal stops the start
        shown = [self._parameter(s.name, getattr(values, s.name)) for s in specs
                 if getattr(values, s.name) != getattr(self.values, s.name)]
        if shown and not self._node.set_parameters_atomically(shown).successful:
            raise TypeError(f"{[p.name for p in shown]}: a value put in effect cannot be set (read-only?)")
        self.values = values
        self._watch(check, apply)
