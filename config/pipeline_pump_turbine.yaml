# Pipeline profile `pump_turbine`: seed 002's blow-out plant over the nodes. 3 guide-vane openings
# (0.001 m closed, 0.006, 0.014: the thesis's Table 20), each collected with the calibrated PID
# controller plus exploration noise (20 episodes of 121 samples), learned by CuGRO at the `cpu`
# networks with short budgets, evaluated in closed loop over topics. Minutes on 2 cores.
#     cugro pipeline --config config/pipeline_pump_turbine.yaml
# The actions travel as on the MuJoCo families: Float64MultiArray, one value, air supply in %
# (the continuous set-up, docs/pump_turbine.md). Node parameters: docs/interfaces.md.
pipeline:
  ros__parameters:
    description: "pump_turbine: 3 guide-vane openings, PID behaviour data, cpu networks, short budgets"
    out_dir: runs/pipeline/pump_turbine
    eval_episodes: 3            # the plant is deterministic; the policy's draws are not
    status_period_s: 10.0
    stall_timeout_s: 600.0
    node_start_timeout_s: 120.0
    final_returns_wait_s: 0.5
simulator:
  ros__parameters:
    mode: lockstep
    task_file: ""
    family: pump_turbine
    num_tasks: 3
    sample_seed: -1
    horizon: 121                # the plant's own episode: t = 0 .. 120 s
    seed: 0
    switch_settle_s: 0.05
collector:
  ros__parameters:
    profile: cpu
    agent: pid
    steps_per_task: 2420        # 20 episodes
    warmup_steps: 0             # a controller needs no random warm-up
    seed: 0
    max_tasks: 3
    log_period_s: 30.0
recorder:
  ros__parameters:
    output_dir: runs/continual/datasets
    drain_timeout_s: 0.5
learner:
  ros__parameters:
    method: cugro
    config: cpu
    config_overrides: ["behavior.epochs=200", "state.steps=3000", "critic.steps=3000", "critic.warm_steps=1500",
                       "evaluation.episodes=3"]   # warm critic: half the first task's steps, as the profile
    checkpoint_dir: runs/continual/checkpoints
    dataset_roots: [runs/continual/datasets]
    sequence_length: 3
eval:
  simulator:
    ros__parameters:
      mode: lockstep
      task_file: ""
      family: pump_turbine
      num_tasks: 3
      sample_seed: -1
      horizon: 121
      seed: 1000
      switch_settle_s: 0.05
      publish_clock: false
  policy:
    ros__parameters:
      seed: 1000
      checkpoint_roots: [runs/continual/checkpoints]
