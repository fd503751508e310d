"""Agents that collect the behavior data, and the table every collection looks them up in.

Shared here: SAC (appendix B, Table 3) and TD3 (Table 4), the loop every agent is driven by, the replay
buffer, the networks and the implicit quantile networks. The projects add their own agents to the table
(core/projects.py): GAC (seed 001, core/gac) and the pump-turbine thesis's DQN, Q-learning, SARSA, AC,
TRPO, PPO and its PID / hysteresis controllers (seed 002, core/pump_turbine/agents).
"""

from __future__ import annotations

import functools
from dataclasses import asdict
from typing import Any, NamedTuple

from cugro_ros.core.agents.loop import Agent, AgentLoop, LoopStats
from cugro_ros.core.agents.replay import Batch, ReplayBuffer
from cugro_ros.core.agents.sac import SAC, SACConfig
from cugro_ros.core.agents.td3 import TD3, TD3Config
from cugro_ros.core.profiles import ConfigError, build_dataclass
from cugro_ros.core.projects import AGENT_TABLES, load_table


class AgentKind(NamedTuple):
    """One row of the agent table: the agent's class, its hyperparameter dataclass, and the one family it is
    made for (a fixed controller of one plant; None: any family)."""

    agent: type
    config: type
    family: str | None = None


SHARED_AGENTS: dict[str, AgentKind] = {"sac": AgentKind(SAC, SACConfig), "td3": AgentKind(TD3, TD3Config)}

# The paper's choice per domain: TD3 for HalfCheetah-Vel ("more stable"), SAC for the others.
DEFAULT_AGENT = {"halfcheetah_vel": "td3"}


@functools.cache
def agent_kinds() -> dict[str, AgentKind]:
    """Every agent by name: the shared ones, then each project's table (core/projects.py), read on first use."""
    kinds = dict(SHARED_AGENTS)
    for reference in AGENT_TABLES:
        kinds.update(load_table(reference))
    return kinds


def default_agent(family: str) -> str:
    return DEFAULT_AGENT.get(family, "sac")


def resolve_agent(kind: str, family: str) -> str:
    """`auto` -> the family's default; otherwise a known agent kind (raises ValueError)."""
    kind = default_agent(family) if kind == "auto" else kind
    kinds = agent_kinds()
    if kind not in kinds:
        raise ValueError(f"unknown agent '{kind}'; known: auto, {', '.join(sorted(kinds))}")
    only = kinds[kind].family
    if only is not None and family != only:
        raise ValueError(f"agent '{kind}' controls the {only} family only, not {family}")
    return kind


def make_config(kind: str, overrides: dict[str, Any] | None = None, where: str = "agent config"):
    """The agent's hyperparameter dataclass with `overrides` applied, built and type-checked as every config
    is (`core.profiles.build_dataclass`); a ConfigError (a ValueError) names `where` and the key."""
    try:
        return build_dataclass(agent_kinds()[kind].config, dict(overrides or {}), where, kind)
    except ConfigError as exc:
        raise ConfigError(str(exc).replace(" unknown key ", f" unknown {kind} hyperparameter ", 1)) from None
    except (TypeError, ValueError) as exc:   # the dataclass's own checks (__post_init__)
        raise ConfigError(f"{where}: bad {kind} hyperparameters {overrides}: {exc}") from None


def make_agent(kind: str, obs_dim: int, act_dim: int, action_low, action_high, config=None, seed: int = 0):
    agent_cls, config_cls, _ = agent_kinds()[kind]
    return agent_cls(obs_dim, act_dim, action_low, action_high, config or config_cls(), seed=seed)


def config_dict(config) -> dict[str, Any]:
    """JSON-friendly hyperparameters (tuples become lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()}


__all__ = [
    "SAC", "SHARED_AGENTS", "TD3", "Agent", "AgentKind", "AgentLoop", "Batch", "LoopStats", "ReplayBuffer",
    "SACConfig", "TD3Config", "agent_kinds", "config_dict", "default_agent", "make_agent", "make_config",
    "resolve_agent",
]
