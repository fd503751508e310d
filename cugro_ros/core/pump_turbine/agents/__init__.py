"""The thesis's agents (seed 002): DQN, Q-learning and SARSA with discrete actions; AC, TRPO and PPO with a
Gaussian actor; the plant's PID and hysteresis controllers as fixed behaviour policies. `AGENTS` is their
rows of the shared agent table (core/projects.py names it)."""

from cugro_ros.core.agents import AgentKind
from cugro_ros.core.pump_turbine.agents.ac import AC, ACConfig
from cugro_ros.core.pump_turbine.agents.controller_agents import (
    HysteresisAgent,
    HysteresisAgentConfig,
    PIDAgent,
    PIDAgentConfig,
)
from cugro_ros.core.pump_turbine.agents.dqn import DQN, DQNConfig
from cugro_ros.core.pump_turbine.agents.ppo import PPO, PPOConfig
from cugro_ros.core.pump_turbine.agents.td_control import SARSA, QLearning, QLearningConfig, SARSAConfig
from cugro_ros.core.pump_turbine.agents.trpo import TRPO, TRPOConfig

AGENTS = {"dqn": AgentKind(DQN, DQNConfig), "q_learning": AgentKind(QLearning, QLearningConfig),
          "sarsa": AgentKind(SARSA, SARSAConfig), "ac": AgentKind(AC, ACConfig), "ppo": AgentKind(PPO, PPOConfig),
          "trpo": AgentKind(TRPO, TRPOConfig),
          # fixed controllers are made for one plant
          "pid": AgentKind(PIDAgent, PIDAgentConfig, "pump_turbine"),
          "hysteresis": AgentKind(HysteresisAgent, HysteresisAgentConfig, "pump_turbine")}

__all__ = ["AC", "AGENTS", "DQN", "PPO", "SARSA", "TRPO", "ACConfig", "DQNConfig", "HysteresisAgent",
           "HysteresisAgentConfig", "PIDAgent", "PIDAgentConfig", "PPOConfig", "QLearning", "QLearningConfig",
           "SARSAConfig", "TRPOConfig"]
