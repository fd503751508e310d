# Tiny collection profile for tests and smoke runs: seconds per task, learns nothing useful.
steps: 400
warmup_steps: 100
updates_per_step: 1
eval_episodes: 2
eval_seed: 1000000
agent: auto
sac: {batch_size: 32, hidden: [32, 32]}
td3: {batch_size: 32, hidden: [32, 32]}
gac: {batch_size: 32, hidden: [32, 32], value_samples: 4, candidates: 4, quantile_samples: 4}
