# CPU default: a few minutes per task on one core (about 150 TD3 / 95 SAC updates/s on one
# torch thread). Hyperparameters are the paper's (Tables 3 and 4); only the budget is smaller.
steps: 25000          # paper: 1M (collect_paper.yaml)
warmup_steps: 5000    # uniform-random actions, no updates
updates_per_step: 1
eval_episodes: 10     # behavior_return / random_return episodes (fixed seeds)
eval_seed: 1000000
agent: auto           # td3 for halfcheetah_vel, sac for the other families
sac: {}
td3: {}
