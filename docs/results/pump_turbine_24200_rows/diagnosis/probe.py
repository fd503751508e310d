"""At four plant states (the fixed start h = 0.767 m, the level it sticks at, two on the way down): the
behaviour model's candidates for task K (percentiles of 256, % air) and critic head K on an air grid.

    python probe.py CHECKPOINT K
"""
import sys

import numpy as np
import torch

from cugro_ros.core.cugro.policy import CuGROPolicy

path, task = sys.argv[1], int(sys.argv[2])
states = [np.array([0.767, 0.767]), np.array([0.807, 0.807]), np.array([0.5, 0.55]), np.array([0.33, 0.32])]
learner = CuGROPolicy.from_checkpoint(path).learner
g = torch.Generator().manual_seed(0)
for obs in states:
    s = learner._tensor(learner.frame.state_norm(task).normalize(obs[None]))
    with torch.no_grad():
        cand = learner.behavior.sample(s, steps=10, solver="dpmpp_2m", generator=g, num_per_state=256,
                                       task_ids=learner._behavior_task(task))
        raw = learner.frame.action_norm(task).denormalize(cand.numpy())[:, 0]
        grid = np.linspace(0, 100, 11)[:, None]
        q = learner.critic(s.expand(len(grid), -1),
                           learner._tensor(learner.frame.action_norm(task).normalize(grid)), task).numpy()
    print("state", obs, "candidates pct:", np.percentile(raw, [5, 25, 50, 75, 95]).round(1))
    print("   Q(grid 0..100):", q.round(2))
