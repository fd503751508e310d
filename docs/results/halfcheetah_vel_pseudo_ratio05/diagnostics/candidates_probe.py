"""Candidates of two checkpoints' behaviour models at one task's real states: spread and the critics' Q.
python candidates_probe.py DATASET TASK CKPT_A CKPT_B"""
import sys

import numpy as np
import torch

from cugro_ros.core.cugro.policy import CuGROPolicy
from cugro_ros.core.data.mcap_io import read_dataset

torch.set_num_threads(1)
ds = read_dataset(sys.argv[1])
task, paths = int(sys.argv[2]), sys.argv[3:5]
learners = [CuGROPolicy.from_checkpoint(p).learner for p in paths]
rows = np.random.default_rng(0).choice(len(ds), 1000, replace=False)
M = 32
for name, lb in zip("AB", learners, strict=True):
    s = torch.tensor(lb.frame.state_norm(task).normalize(ds.obs[rows]), dtype=torch.float32)
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        cand = lb.behavior.sample(s, steps=lb.config.acting.steps, solver=lb.config.acting.solver, generator=g,
                                  num_per_state=M, task_ids=lb._behavior_task(task)).reshape(len(s), M, -1)
        spread = cand.std(1).mean().item()
        a_data = torch.tensor(lb.frame.action_norm(task).normalize(ds.actions[rows]), dtype=torch.float32)
        dist_data = (cand - a_data[:, None]).norm(dim=-1).min(1).values.mean().item()
        line = f"{name} {paths['AB'.index(name)]}: spread {spread:.3f}, nearest-to-data {dist_data:.3f}"
        for cname, lc in zip("AB", learners, strict=True):
            q = lc.critic(s.repeat_interleave(M, 0), cand.reshape(len(s) * M, -1), task).reshape(len(s), M)
            qd = lc.critic(s, a_data, task)
            line += (f" | critic {cname}: Q mean {q.mean():.3f} max {q.max(1).values.mean():.3f}"
                     f" data {qd.mean():.3f}")
    print(line, flush=True)
