# The README's short demo (scripts/run.sh): about a minute per task, paper hyperparameters.
steps: 6000
warmup_steps: 1000
updates_per_step: 1
eval_episodes: 5
eval_seed: 1000000
agent: auto
sac: {}
td3: {}
