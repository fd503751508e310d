"""VP-SDE diffusion: schedule, dense U-Net noise predictor, DSM loss and ODE samplers, each swappable.

See docs/diffusion.md for the equations and the defaults.
"""

from cugro_ros.core.diffusion.loss import noise_prediction_loss
from cugro_ros.core.diffusion.models import BehaviorModel, StateModel
from cugro_ros.core.diffusion.networks import DenseUNet, DenseUNetConfig
from cugro_ros.core.diffusion.samplers import SOLVERS, Solver, get_solver, register_solver, sample
from cugro_ros.core.diffusion.schedule import VPSchedule

__all__ = [
    "SOLVERS", "BehaviorModel", "DenseUNet", "DenseUNetConfig", "Solver", "StateModel", "VPSchedule",
    "get_solver", "noise_prediction_loss", "register_solver", "sample",
]
