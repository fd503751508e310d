"""States of one checkpoint's own task-K rollouts (SfBC acting, seeds 20000..), then at those states and at the
dataset's: each model's candidates' best Q (under critic B) and how much its task condition moves its mean
action (||E[a | s, K] - E[a | s, K-1]||, 32 draws).   python onpolicy_probe.py DATASET K ROLLOUT_CKPT CKPT_A CKPT_B"""
import sys

import numpy as np
import torch

from cugro_ros.core.cugro.policy import CuGROPolicy
from cugro_ros.core.data.mcap_io import read_dataset
from cugro_ros.core.tasks import make_env

torch.set_num_threads(1)
ds = read_dataset(sys.argv[1])
K = int(sys.argv[2])
roller = CuGROPolicy.from_checkpoint(sys.argv[3])
roller.reseed(20000, K)
spec = roller.task_info(K)["spec"]
env = make_env(spec)
states, vels = [], []
for ep in range(5):
    obs, _ = env.reset(seed=20000 + ep)
    done = False
    while not done:
        states.append(obs)
        obs, r, term, trunc, info = env.step(roller.act(obs, K))
        vels.append(info.get("x_velocity", np.nan))
        done = term or trunc
states = np.array(states)
print(f"rollouts of {sys.argv[3]}: {len(states)} states, mean x velocity {np.nanmean(vels):.3f}")
learners = [CuGROPolicy.from_checkpoint(p).learner for p in sys.argv[4:6]]
critic = learners[1].critic
M = 32
for where, S in (("rollout", states), ("data", ds.obs[np.random.default_rng(0).choice(len(ds), 1000, replace=False)])):
    for name, lb in zip(sys.argv[4:6], learners, strict=True):
        s = torch.tensor(lb.frame.state_norm(K).normalize(S), dtype=torch.float32)
        g = torch.Generator().manual_seed(1)
        with torch.no_grad():
            means = []
            for k in (K, K - 1):
                c = lb.behavior.sample(s, steps=lb.config.acting.steps, solver=lb.config.acting.solver, generator=g,
                                       num_per_state=M, task_ids=lb._behavior_task(k)).reshape(len(s), M, -1)
                means.append(c.mean(1))
                if k == K:
                    q = critic(s.repeat_interleave(M, 0), c.reshape(len(s) * M, -1), K).reshape(len(s), M)
                    spread = c.std(1).mean().item()
            shift = (means[0] - means[1]).norm(dim=-1).mean().item()
        print(f"{where:8s} {name}: best-of-32 Q (critic B) {q.max(1).values.mean():.3f}, mean Q {q.mean():.3f}, "
              f"spread {spread:.3f}, task-condition shift {shift:.3f}", flush=True)
