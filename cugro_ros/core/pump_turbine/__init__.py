"""The pump-turbine thesis of seed 002: the pumped-storage blow-out plant (a reversible pump-turbine's
housing blown out with compressed air), its reduced model, its gymnasium env in the thesis's three
set-ups, the hysteresis and PID controllers, the calibration against the thesis's Table 6, the thesis's
agents (agents/) and their training (docs/pump_turbine.md); the `pump_turbine` task family (family.py)."""

from cugro_ros.core.pump_turbine.env import ENV_IDS, PumpTurbineEnv, register_envs
from cugro_ros.core.pump_turbine.plant import PlantError, PlantParams

register_envs()

__all__ = ["ENV_IDS", "PlantError", "PlantParams", "PumpTurbineEnv", "register_envs"]
