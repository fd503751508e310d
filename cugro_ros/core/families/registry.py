"""Which families exist: the built-in ones (the shared MuJoCo families and those the suite's projects
register, core/projects.py), those packages add through the `cugro_ros.task_families` entry-point group,
and those a spec or task file defines (core/families/definition.py).

A package adds a family with, in its pyproject.toml::

    [project.entry-points."cugro_ros.task_families"]
    my_pendulum = "my_pkg.families:PENDULUM"     # a mapping in the task-file form; `name` may be left out

Entry points are read once per process, and only when a name is not built in.
"""

from __future__ import annotations

import functools
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from cugro_ros.core.families.builtin import MUJOCO_FAMILIES
from cugro_ros.core.families.definition import family_from_definition
from cugro_ros.core.families.family import TaskFamily
from cugro_ros.core.families.params import TaskSpecError
from cugro_ros.core.projects import FAMILY_TABLES, load_table

ENTRY_POINT_GROUP = "cugro_ros.task_families"


@functools.cache
def builtin_families() -> dict[str, TaskFamily]:
    """The families the suite ships, by name: the shared ones, then each project's (read on first use)."""
    families = dict(MUJOCO_FAMILIES)
    for reference in FAMILY_TABLES:
        families.update((family.name, family) for family in load_table(reference))
    return families


def _provider(ep: EntryPoint) -> str:
    dist = f"package {ep.dist.name} {ep.dist.version}" if ep.dist is not None else "an installed package"
    return f"{dist} (entry point {ENTRY_POINT_GROUP}: {ep.name} = {ep.value})"


def _load(ep: EntryPoint) -> TaskFamily:
    where = f"entry point {ENTRY_POINT_GROUP}: {ep.name} = {ep.value}"
    if ep.name in builtin_families():
        raise TaskSpecError(f"{where}: '{ep.name}' is a built-in family's name")
    try:
        obj = ep.load()
    except Exception as exc:  # noqa: BLE001 - a broken plug-in is named, not raised through
        raise TaskSpecError(f"{where} cannot be loaded: {type(exc).__name__}: {exc}") from None
    if not isinstance(obj, dict):
        raise TaskSpecError(f"{where} must be a mapping in the task-file form, got {type(obj).__name__}")
    if obj.get("name", ep.name) != ep.name:
        raise TaskSpecError(f"{where}: its mapping's name '{obj['name']}' is not the entry point's name")
    return family_from_definition({**obj, "name": ep.name, "provided_by": _provider(ep)}, where)


@functools.lru_cache(maxsize=1)
def entry_point_families() -> tuple[dict[str, TaskFamily], dict[str, str]]:
    """(families, errors): each entry point's family, or the one-line reason it cannot be used."""
    families, errors = {}, {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            families[ep.name] = _load(ep)
        except TaskSpecError as exc:
            errors[ep.name] = str(exc)
    return families, errors


def known_families() -> dict[str, TaskFamily]:
    """Every usable family by name: built in first, then entry points."""
    return {**builtin_families(), **entry_point_families()[0]}


def get_family(name: Any) -> TaskFamily:
    """The built-in or entry-point family called `name`."""
    if not isinstance(name, str):
        raise TaskSpecError(f"task spec field 'family' must be a string, got {type(name).__name__}")
    if name in builtin_families():
        return builtin_families()[name]
    families, errors = entry_point_families()
    if name in families:
        return families[name]
    if name in errors:
        raise TaskSpecError(errors[name])
    raise TaskSpecError(f"unknown task family '{name}' in field 'family'; known: {sorted(known_families())} "
                        "(or define one in the task file: family: {name: ..., env_id: ...})")


def resolve_family(family: Any, where: str = "family") -> TaskFamily:
    """A family given as a name or as a definition mapping (a task file's `family`), or a family itself."""
    if isinstance(family, TaskFamily):
        return family
    if isinstance(family, dict):
        name = family.get("name")
        if isinstance(name, str) and name in known_families():
            raise TaskSpecError(f"{where}: '{name}' is already a family ({get_family(name).source}); "
                                "name yours differently, or give the name alone")
        return family_from_definition(family, where)
    return get_family(family)


def family_of(name: Any, definition: dict[str, Any] | None) -> TaskFamily:
    """The family of a spec: its own definition when it carries one, else the one registered by name."""
    if definition is None:
        return get_family(name)
    if name in builtin_families():
        raise TaskSpecError(f"task spec of built-in family '{name}' carries a definition")
    family = family_from_definition(definition, "task spec field 'definition'")
    if family.name != name:
        raise TaskSpecError(f"task spec field 'family' is '{name}', its definition's name '{family.name}'")
    return family
