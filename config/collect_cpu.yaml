# CPU default: the paper's hyperparameters (Tables 3 and 4) with a smaller budget (its speed:
# docs/experiments/performance.md).
steps: 25000          # paper: 1M (collect_paper.yaml)
warmup_steps: 5000    # uniform-random actions, no updates
updates_per_step: 1
eval_episodes: 10     # behavior_return / random_return episodes (fixed seeds)
eval_seed: 1000000
agent: auto           # td3 for halfcheetah_vel, sac for the other families
sac: {}
gac: {hidden: [128, 128], value_samples: 8, candidates: 8, quantile_samples: 8}  # ours: GAC (seed 001) at CPU
                     # scale, a fifth of the defaults' update time (docs/experiments/gac.md)
td3: {}
