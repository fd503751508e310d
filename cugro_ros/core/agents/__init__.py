"""Agents that collect the behavior data: SAC (appendix B, Table 3), TD3 (Table 4), the Generative
Actor Critic (seed 001); the thesis's agents of seed 002 (DQN, Q-learning, SARSA with discrete
actions; AC, TRPO, PPO with a Gaussian actor); and the pump-turbine PID and hysteresis controllers
(seed 002) as fixed behaviour policies."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from cugro_ros.core.agents.ac import AC, ACConfig
from cugro_ros.core.agents.controller import HysteresisAgent, HysteresisAgentConfig, PIDAgent, PIDAgentConfig
from cugro_ros.core.agents.dqn import DQN, DQNConfig
from cugro_ros.core.agents.gac import GAC, GACConfig
from cugro_ros.core.agents.loop import Agent, AgentLoop, LoopStats
from cugro_ros.core.agents.ppo import PPO, PPOConfig
from cugro_ros.core.agents.replay import Batch, ReplayBuffer
from cugro_ros.core.agents.sac import SAC, SACConfig
from cugro_ros.core.agents.td3 import TD3, TD3Config
from cugro_ros.core.agents.td_control import SARSA, QLearning, QLearningConfig, SARSAConfig
from cugro_ros.core.agents.trpo import TRPO, TRPOConfig
from cugro_ros.core.profiles import ConfigError, build_dataclass

AGENTS: dict[str, tuple[type, type]] = {"sac": (SAC, SACConfig), "td3": (TD3, TD3Config),
                                        "gac": (GAC, GACConfig),
                                        "dqn": (DQN, DQNConfig), "q_learning": (QLearning, QLearningConfig),
                                        "sarsa": (SARSA, SARSAConfig), "ac": (AC, ACConfig),
                                        "ppo": (PPO, PPOConfig), "trpo": (TRPO, TRPOConfig),
                                        "pid": (PIDAgent, PIDAgentConfig),
                                        "hysteresis": (HysteresisAgent, HysteresisAgentConfig)}
# Discrete-action agents: one action dimension, acting with two (or more) levels of it.
DISCRETE = ("dqn", "q_learning", "sarsa")

# The paper's choice per domain: TD3 for HalfCheetah-Vel ("more stable"), SAC for the others.
DEFAULT_AGENT = {"halfcheetah_vel": "td3"}
# Fixed controllers are made for one plant.
FAMILY_ONLY = {"pid": "pump_turbine", "hysteresis": "pump_turbine"}


def default_agent(family: str) -> str:
    return DEFAULT_AGENT.get(family, "sac")


def resolve_agent(kind: str, family: str) -> str:
    """`auto` -> the family's default; otherwise a known agent kind (raises ValueError)."""
    kind = default_agent(family) if kind == "auto" else kind
    if kind not in AGENTS:
        raise ValueError(f"unknown agent '{kind}'; known: auto, {', '.join(sorted(AGENTS))}")
    if kind in FAMILY_ONLY and family != FAMILY_ONLY[kind]:
        raise ValueError(f"agent '{kind}' controls the {FAMILY_ONLY[kind]} family only, not {family}")
    return kind


def make_config(kind: str, overrides: dict[str, Any] | None = None, where: str = "agent config"):
    """The agent's hyperparameter dataclass with `overrides` applied, built and type-checked as every config
    is (`core.profiles.build_dataclass`); a ConfigError (a ValueError) names `where` and the key."""
    try:
        return build_dataclass(AGENTS[kind][1], dict(overrides or {}), where, kind)
    except ConfigError as exc:
        raise ConfigError(str(exc).replace(" unknown key ", f" unknown {kind} hyperparameter ", 1)) from None
    except (TypeError, ValueError) as exc:   # the dataclass's own checks (__post_init__)
        raise ConfigError(f"{where}: bad {kind} hyperparameters {overrides}: {exc}") from None


def make_agent(kind: str, obs_dim: int, act_dim: int, action_low, action_high, config=None, seed: int = 0):
    agent_cls, config_cls = AGENTS[kind]
    return agent_cls(obs_dim, act_dim, action_low, action_high, config or config_cls(), seed=seed)


def config_dict(config) -> dict[str, Any]:
    """JSON-friendly hyperparameters (tuples become lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()}


__all__ = [
    "AC", "AGENTS", "DISCRETE", "DQN", "GAC", "GACConfig", "PPO", "SAC", "SARSA", "TD3", "TRPO", "ACConfig",
    "Agent", "AgentLoop", "Batch", "DQNConfig", "LoopStats", "PPOConfig", "QLearning", "QLearningConfig",
    "ReplayBuffer", "SACConfig", "SARSAConfig", "TD3Config", "TRPOConfig",
    "config_dict", "default_agent", "make_agent", "make_config", "resolve_agent",
]
