# A short demo collection: paper hyperparameters with a small budget (docs/collection.md).
steps: 5000
warmup_steps: 1000
updates_per_step: 1
eval_episodes: 5
eval_seed: 1000000
agent: auto
sac: {}
td3: {}
