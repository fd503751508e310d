# CPU default: a few minutes per task on one core (about 150 TD3 / 95 SAC updates/s on one
# torch thread). Hyperparameters are the paper's (Tables 3 and 4); only the budget is smaller.
steps: 25000          # paper: 1M (collect_paper.yaml)
warmup_steps: 5000    # uniform-random actions, no updates
updates_per_step: 1
eval_episodes: 10     # behavior_return / random_return episodes (fixed seeds)
eval_seed: 1000000
agent: auto           # td3 for halfcheetah_vel, sac for the other families
sac: {}
gac: {hidden: [128, 128], value_samples: 8, candidates: 8, quantile_samples: 8}  # GAC (seed 001) at CPU scale:
                     # 57 ms per update against 276 ms at the defaults (one busy core; TD3 30 ms)
td3: {}
