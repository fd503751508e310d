"""The pumped-storage blow-out plant of seed 002 (a reversible pump-turbine's housing blown out with
compressed air): the reduced plant model, its gymnasium env in the thesis's three set-ups, the
hysteresis and PID controllers, and the calibration against the thesis's Table 6
(docs/pump_turbine.md)."""

from cugro_ros.core.pump_turbine.env import ENV_IDS, PumpTurbineEnv, register_envs
from cugro_ros.core.pump_turbine.plant import PlantError, PlantParams

register_envs()

__all__ = ["ENV_IDS", "PlantError", "PlantParams", "PumpTurbineEnv", "register_envs"]
