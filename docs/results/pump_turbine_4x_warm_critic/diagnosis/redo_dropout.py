"""Diagnostic only (not product code): redo_from.py with the behaviour model's task one-hot zeroed on a random
fraction P of its training rows (condition dropout); acting and replay keep the one-hot.
    python docs/results/pump_turbine_4x_warm_critic/diagnosis/redo_dropout.py P START DATASETS_DIR OUT EPISODES SEED

Run from the repository root (it runs redo_from.py beside it by that path). The screen in docs/pump_turbine.md:
P 0.2, START runs/quality/pump_turbine_x4w/collect_0/seed_0/cugro/task_01, 20 episodes from 30000.
"""
import runpy
import sys

import torch

from cugro_ros.core.diffusion import models

P = float(sys.argv.pop(1))


def loss(self, states, actions, task_ids=None, generator=None, shard=(0, 1), target=None):
    cond = self.condition(states, task_ids)
    if task_ids is not None and P > 0:
        drop = torch.rand(cond.shape[0], generator=generator) < P
        cond = cond.clone()
        cond[drop, self.state_dim:] = 0
    return models.noise_prediction_loss(self.net, self.schedule, actions, cond, generator, shard, target)


models.BehaviorModel.loss = loss
sys.argv[0] = "docs/results/pump_turbine_4x_warm_critic/diagnosis/redo_from.py"
runpy.run_path("docs/results/pump_turbine_4x_warm_critic/diagnosis/redo_from.py", run_name="__main__")
