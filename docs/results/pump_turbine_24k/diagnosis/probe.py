"""At four plant states (the fixed start h = 0.767 m, the level it sticks at, two on the way down): the
behaviour model's candidates for task K (percentiles of 256, % air) and critic head K on an air grid.

    python probe.py CHECKPOINT K
"""
import sys, numpy as np, torch
from cugro_ros.core.cugro.policy import CuGROPolicy
path, task = sys.argv[1], int(sys.argv[2])
states = [np.array([0.767, 0.767]), np.array([0.807, 0.807]), np.array([0.5, 0.55]), np.array([0.33, 0.32])]
pol = CuGROPolicy.from_checkpoint(path); L = pol.learner
g = torch.Generator().manual_seed(0)
for obs in states:
    s = L._tensor(L.frame.state_norm(task).normalize(obs[None]))
    with torch.no_grad():
        cand = L.behavior.sample(s, steps=10, solver="dpmpp_2m", generator=g, num_per_state=256, task_ids=L._behavior_task(task))
        raw = L.frame.action_norm(task).denormalize(cand.numpy())[:, 0]
        grid = np.linspace(0, 100, 11)[:, None]
        gn = L._tensor(L.frame.action_norm(task).normalize(grid))
        q = L.critic(s.expand(len(grid), -1), gn, task).numpy()
    print("state", obs, "candidates pct:", np.percentile(raw, [5, 25, 50, 75, 95]).round(1))
    print("   Q(grid 0..100):", q.round(2))
