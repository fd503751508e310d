"""Profiles: the one place a profile name becomes a file, and the one configuration error type.

A profile is `config/<kind>_<name>.yaml` (kinds: `learner`, `collect`, `pipeline`), looked
up in the source tree's config/ and then in every ament prefix's share/cugro_ros/config (a colcon or
apt install). A value with a .yaml/.yml suffix or a path separator is a file path instead.
"""

from __future__ import annotations

import os
from pathlib import Path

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
