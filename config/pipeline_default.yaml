# Pipeline profile `default`, the README's main command (scripts/run.sh):
#      cugro pipeline --config config/pipeline_default.yaml
# 3 HalfCheetah-Vel tasks (reference goals 0.075, 0.45, 0.825 m/s), 200-step episodes. Per task a
# TD3 agent learns from scratch while it acts through the simulator (5,000 transitions, the paper's
# hyperparameters), the recorder writes its stream, and at the switch the learner trains CuGRO
# (the `cpu` profile's networks with a budget that fits the 20-minute target on 2 cores) while the
# next task is collected; the policy node hot-reloads each checkpoint and 5 closed-loop episodes per
# seen task run through the evaluation simulator over topics.
#
# An ordinary ROS 2 parameter file: every node gets `--ros-args --params-file <this file>` (the
# launch file passes the same one); the `pipeline` section is read by `cugro pipeline` only.
# `cugro pipeline` replaces the paths below with its run directory. Parameters: docs/pipeline.md.
pipeline:
  ros__parameters:
    description: "default: 3 HalfCheetah-Vel tasks, 5k transitions each, CuGRO cpu networks (<= 20 min)"
    out_dir: runs/pipeline/default
    eval_episodes: 5
    status_period_s: 15.0
    stall_timeout_s: 600.0
simulator:
  ros__parameters:
    mode: lockstep
    task_file: ""
    family: halfcheetah_vel
    num_tasks: 3
    sample_seed: -1
    horizon: 200
    seed: 0
    switch_settle_s: 0.25
collector:
  ros__parameters:
    profile: demo               # config/collect_demo.yaml: TD3 with the paper's hyperparameters
    steps_per_task: 5000
    warmup_steps: 1000
    seed: 0
    max_tasks: 3
    log_period_s: 30.0
recorder:
  ros__parameters:
    output_dir: runs/continual/datasets
learner:
  ros__parameters:
    method: cugro
    config: cpu                 # config/learner_cpu.yaml: its behaviour budget in epochs (48 + 48 newest-first:
                                # about 7,500 steps over the 3 tasks here), smaller state and critic budgets
    config_overrides: ["state.steps=2000", "critic.steps=2000", "critic.warm_steps=1000", "evaluation.episodes=5"]
    checkpoint_dir: runs/continual/checkpoints
    dataset_roots: [runs/continual/datasets]
    sequence_length: 3          # the last task skips the state model (learner_cpu: train_on_final_task false)
eval:
  simulator:
    ros__parameters:
      mode: lockstep
      task_file: ""
      family: halfcheetah_vel
      num_tasks: 3
      sample_seed: -1
      horizon: 200
      seed: 1000                # evaluation episode e is reset with seed 1000 + e (as `cugro evaluate`)
      switch_settle_s: 0.25
      publish_clock: false      # /clock belongs to the collection simulator
  policy:
    ros__parameters:
      seed: 1000
      checkpoint_roots: [runs/continual/checkpoints]
