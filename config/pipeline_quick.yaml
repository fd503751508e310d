# Pipeline profile `quick`: 3 HalfCheetah-Vel tasks (reference goals 0.075, 0.45, 0.825 m/s), full
# 200-step episodes, 2,000 transitions per task (TD3 from scratch), the learner's `cpu` networks with
# a small step budget: a smoke run of the whole loop, not a result (its wall time: docs/pipeline.md).
#      cugro pipeline --config config/pipeline_quick.yaml
# Same layout as pipeline_default.yaml (see there and docs/pipeline.md).
pipeline:
  ros__parameters:
    description: "quick: 3 HalfCheetah-Vel tasks, 2k transitions each, short learning (< 5 min)"
    out_dir: runs/pipeline/quick
    eval_episodes: 3
    status_period_s: 10.0
    stall_timeout_s: 300.0
simulator:
  ros__parameters:
    mode: lockstep
    task_file: ""
    family: halfcheetah_vel
    num_tasks: 3
    sample_seed: -1
    horizon: 200
    seed: 0
collector:
  ros__parameters:
    profile: demo
    steps_per_task: 2000
    warmup_steps: 500
    seed: 0
    max_tasks: 3
recorder:
  ros__parameters:
    output_dir: runs/continual/datasets
learner:
  ros__parameters:
    method: cugro
    config: cpu
    config_overrides: ["behavior.epochs=null", "behavior.steps=600", "state.steps=500", "critic.steps=800",
                       "critic.warm_steps=400", "replay.steps=10", "evaluation.episodes=3"]   # epochs=null: as pipeline_default.yaml
    checkpoint_dir: runs/continual/checkpoints
    dataset_roots: [runs/continual/datasets]
    sequence_length: 3
eval:
  simulator:
    ros__parameters:
      mode: lockstep
      task_file: ""
      family: halfcheetah_vel
      num_tasks: 3
      sample_seed: -1
      horizon: 200
      seed: 1000
      publish_clock: false
  policy:
    ros__parameters:
      seed: 1000
      checkpoint_roots: [runs/continual/checkpoints]
