"""The `pump_turbine` task family: the blow-out plant as tasks of the shared task layer, shipped beside the
built-in MuJoCo families (core/projects.py names `FAMILIES`)."""

from __future__ import annotations

from cugro_ros.core.families.family import TaskFamily, env_reward
from cugro_ros.core.families.params import ScalarParam
from cugro_ros.core.pump_turbine.env import register_envs

# The continuous air supply (Eqs. 44-45, reward Eq. 48); the tasks are guide-vane openings: the thesis's
# closed vanes (g_min) and its Table 20 openings.
PUMP_TURBINE = TaskFamily(
    "pump_turbine", "PumpTurbine-Continuous-v0", (ScalarParam("guide_vane", 0.001, 0.034),),
    env_reward, tuple({"guide_vane": g} for g in (0.001, 0.006, 0.014, 0.034)),
    doc="blow the water out of a pump-turbine housing and hold it between h_crit and h_blow-out "
        "(guide-vane opening in m; 121 samples of 1 s)",
    params_to_env=True, register=register_envs,
)

FAMILIES = (PUMP_TURBINE,)
