"""DSM loss of checkpoints' behaviour models on one task's real rows (same noise draws for every checkpoint),
in each checkpoint's own policy frame, per diffusion-time band.   python behavior_fit.py DATASET TASK CKPT..."""
import sys

import numpy as np
import torch

from cugro_ros.core.cugro.policy import CuGROPolicy
from cugro_ros.core.data.mcap_io import read_dataset

torch.set_num_threads(1)
ds = read_dataset(sys.argv[1])
task = int(sys.argv[2])
for path in sys.argv[3:]:
    learner = CuGROPolicy.from_checkpoint(path).learner
    s, a = learner.frame.normalize(ds.obs, ds.actions, np.full(len(ds), task))
    s, a = torch.tensor(s, dtype=torch.float32), torch.tensor(a, dtype=torch.float32)
    model, sched = learner.behavior, learner.behavior.schedule
    g = torch.Generator().manual_seed(0)
    bands = {"t<0.1": [], "0.1-0.5": [], ">0.5": []}
    with torch.no_grad():
        for _draw in range(4):
            for i in range(0, len(s), 4096):
                x0, st = a[i:i + 4096], s[i:i + 4096]
                t = torch.rand(len(x0), generator=g) * (1 - 1e-3) + 1e-3
                z = torch.randn(x0.shape, generator=g)
                xt = sched.alpha(t)[:, None] * x0 + sched.sigma(t)[:, None] * z
                cond = model.condition(st, torch.full((len(x0),), task, dtype=torch.long))
                eps = model.net(xt, t, cond)
                err = ((eps - z) ** 2).sum(1)
                for name, m in (("t<0.1", t < 0.1), ("0.1-0.5", (t >= 0.1) & (t < 0.5)), (">0.5", t >= 0.5)):
                    bands[name].append(err[m])
    print(path, "  ".join(f"{k} {torch.cat(v).mean():.4f}" for k, v in bands.items()),
          f"all {torch.cat([torch.cat(v) for v in bands.values()]).mean():.4f}", flush=True)
