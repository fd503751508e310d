# The paper's budget (appendix B): 1M steps per task; about 2-3 hours per task on one CPU core.
steps: 1000000
warmup_steps: 10000   # not given by the paper; CleanRL uses 5k (SAC) and 25k (TD3)
updates_per_step: 1
eval_episodes: 10
eval_seed: 1000000
agent: auto
sac: {}
gac: {}              # the Generative Actor Critic (seed 001): GACConfig defaults
td3: {}
