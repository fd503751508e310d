"""The Generative Actor Critic of seed 001 (Tessler et al. 2019; agent.py), and its row of the shared agent
table (core/projects.py names `AGENTS`)."""

from cugro_ros.core.agents import AgentKind
from cugro_ros.core.gac.agent import GAC, GACConfig

AGENTS = {"gac": AgentKind(GAC, GACConfig)}
