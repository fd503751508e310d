"""Profiles: the one place a profile name becomes a file, the one configuration error type, the one
typed builder that turns a profile's mapping into its dataclass (`build_dataclass`), and the one
`KEY=VALUE` override parser (`parse_overrides`: `cugro train --set`, `agent-benchmark --set`, the
pump-turbine commands, the learner node's `config_overrides`).

A profile is `config/<kind>_<name>.yaml` (kinds: `learner`, `collect`, `pipeline`), looked
up in the source tree's config/ and then in every ament prefix's share/cugro_ros/config (a colcon or
apt install). A value with a .yaml/.yml suffix or a path separator is a file path instead.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import types
import typing
from collections.abc import Iterable
from pathlib import Path
from typing import Any

LABELS = {"learner": "config", "collect": "collection", "pipeline": "pipeline"}


class ConfigError(ValueError):
    """A configuration is invalid: a profile file, a parameter, an override. The message names the
    file (or parameter) and the key, e.g. "config/learner_cpu.yaml: critic.steps: must be >= 1"."""


def config_dirs() -> list[Path]:
    """Where profile names are looked up: the source tree's config/, then each ament prefix's share."""
    dirs = [Path(__file__).resolve().parents[2] / "config"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidate = Path(prefix) / "share" / "cugro_ros" / "config"
            if candidate not in dirs:
                dirs.append(candidate)
    return dirs


def is_path(text: str) -> bool:
    return Path(text).suffix in (".yaml", ".yml") or os.sep in text


def find_profile(kind: str, name_or_path: str | os.PathLike) -> Path:
    """The YAML file of profile `name_or_path` of `kind`; ConfigError naming what was searched."""
    if kind not in LABELS:
        raise ValueError(f"unknown profile kind '{kind}'; known: {list(LABELS)}")
    text = str(name_or_path)
    label = LABELS[kind]
    if is_path(text):
        path = Path(text)
        if not path.is_file():
            raise ConfigError(f"{label} profile file {path} does not exist")
        return path
    dirs = config_dirs()
    for directory in dirs:
        candidate = directory / f"{kind}_{text}.yaml"
        if candidate.is_file():
            return candidate
    known = sorted({p.stem[len(kind) + 1:] for d in dirs if d.is_dir() for p in d.glob(f"{kind}_*.yaml")})
    raise ConfigError(f"unknown {label} profile '{text}': no {kind}_{text}.yaml in {[str(d) for d in dirs]}; "
                      f"known: {known}")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _coerce(tp: Any, value: Any, source: str, key: str) -> Any:
    """`value` checked against the annotation `tp` (int, float, str, bool, list, tuple, dict, X | None,
    dataclass)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(tp)
        if value is None and type(None) in options:
            return None
        inner = [t for t in options if t is not type(None)]
        return _coerce(inner[0], value, source, key)
    if dataclasses.is_dataclass(tp):
        return build_dataclass(tp, value, source, key)
    if origin is dict:
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            raise ConfigError(f"{source}: '{key}' must be a mapping with string keys, got {value!r}")
        return dict(value)
    if origin is tuple:   # tuple[X, ...] (any length) or tuple[X, Y] (fixed); YAML and JSON give a list
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{source}: '{key}' must be a list, got {type(value).__name__}")
        items = [args[0]] * len(value) if len(args) == 2 and args[1] is Ellipsis else list(args)
        if len(items) != len(value):
            raise ConfigError(f"{source}: '{key}' must have {len(items)} values, got {len(value)}")
        return tuple(_coerce(t, v, source, f"{key}[{i}]") for i, (t, v) in enumerate(zip(items, value, strict=True)))
    if origin is list:
        (item,) = typing.get_args(tp)
        if not isinstance(value, list):
            raise ConfigError(f"{source}: '{key}' must be a list, got {type(value).__name__}")
        return [_coerce(item, v, source, f"{key}[{i}]") for i, v in enumerate(value)]
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: '{key}' must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: '{key}' must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str):  # YAML 1.1 reads "1e-4" as a string
            try:
                value = float(value)
            except ValueError:
                raise ConfigError(f"{source}: '{key}' must be a number, got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{source}: '{key}' must be a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: '{key}' must be a string, got {value!r}")
        return value
    raise ConfigError(f"{source}: '{key}' has unsupported type {_type_name(tp)}")  # pragma: no cover


def build_dataclass(cls: type, data: Any, source: str, prefix: str = "") -> Any:
    """`cls(**data)` with every key known and every value of its annotated type (nested dataclasses,
    lists, optionals, dict[str, ...] mappings); ConfigError naming `source` and the dotted key."""
    where = prefix or "top level"
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: '{where}' must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in data:
        if key not in names:
            dotted = f"{prefix}.{key}" if prefix else str(key)
            raise ConfigError(f"{source}: unknown key '{dotted}' (known in {where}: {', '.join(names)})")
    kwargs = {}
    for name in names:
        if name in data:
            dotted = f"{prefix}.{name}" if prefix else name
            kwargs[name] = _coerce(hints[name], data[name], source, dotted)
    return cls(**kwargs)


# A number YAML 1.1 does not read as one: an exponent without a dot ("1e-3", "5E4").
_YAML11_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def parse_override(text: str, where: str = "override") -> tuple[str, Any]:
    """`KEY=VALUE` -> (KEY, VALUE): split at the first `=` (VALUE may hold more), KEY stripped and non-empty,
    VALUE read as YAML (`[8, 4]` a list, `null` None, `true` a bool, `1e-3` a float, anything else a
    string). The one meaning of an override: VALUE replaces the whole value at KEY (a list or mapping is
    not merged) and the receiver checks it against its type. `where` names the source in the ConfigError."""
    import yaml

    key, sep, value = str(text).partition("=")
    if not sep:
        raise ConfigError(f"{where} {text!r}: expected KEY=VALUE")
    key = key.strip()
    if not key:
        raise ConfigError(f"{where} {text!r}: the key before '=' is empty")
    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError as exc:
        reason = str(exc).splitlines()[0]
        raise ConfigError(f"{where} {text!r}: the value is not valid YAML ({reason})") from None
    if isinstance(parsed, str) and _YAML11_FLOAT.fullmatch(parsed.strip()):   # YAML 1.1 leaves "1e-3" a string
        parsed = float(parsed)
    return key, parsed


def parse_overrides(items: Iterable[str], where: str = "override") -> dict[str, Any]:
    """Every `KEY=VALUE` of `items` (`parse_override`), in order; a later one for the same KEY replaces an earlier."""
    return dict(parse_override(item, where) for item in items)
