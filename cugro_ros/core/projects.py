"""The suite's projects, and the tables in which each registers what it adds to the shared ones.

Three projects sit on the shared pieces of core (tasks and families, data, evaluation, the agents' loop
and buffer, ...): CuGRO (core/cugro), the pump-turbine thesis of seed 002 (core/pump_turbine) and GAC of
seed 001 (core/gac). A project imports shared modules and never another project; no shared module imports
a project (the import-linter contracts in pyproject.toml). A project's agents and task families reach the
shared tables through the project's own table, named below as 'module:attribute' and imported by the
shared registry the first time it is asked (core/agents, core/families/registry.py). A list here rather
than entry points: those need the package's installed metadata, which a source checkout on PYTHONPATH
does not have.
"""

from __future__ import annotations

import importlib
from typing import Any

# Each a {name: AgentKind} mapping, in the order the agents are listed (`cugro collect --agent`).
AGENT_TABLES = ("cugro_ros.core.gac:AGENTS", "cugro_ros.core.pump_turbine.agents:AGENTS")
# Each a tuple of TaskFamily, shipped beside the shared built-in ones.
FAMILY_TABLES = ("cugro_ros.core.pump_turbine.family:FAMILIES",)


def load_table(reference: str) -> Any:
    """The object a 'module:attribute' reference of the tables above names."""
    module, _, attribute = reference.partition(":")
    return getattr(importlib.import_module(module), attribute)
