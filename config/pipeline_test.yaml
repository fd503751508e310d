# Pipeline profile `test`: what the end-to-end test runs. 2 HalfCheetah-Vel tasks, 40-step episodes,
# a few hundred transitions per task and the learner's tiny `test` networks: tens of seconds, the
# scores mean nothing.      cugro pipeline --config config/pipeline_test.yaml
#
# A pipeline profile is an ordinary ROS 2 parameter file: `cugro pipeline` starts every node with
# `--ros-args --params-file <this file>` and launch/continual.launch.py passes the same file. The
# `pipeline` section is read by `cugro pipeline` only (no node has that name). `cugro pipeline`
# replaces the paths (output_dir, checkpoint_dir, dataset_roots, checkpoint_roots) with its run
# directory; the values here are what the launch file uses. Node parameters: docs/interfaces.md,
# docs/pipeline.md.
pipeline:
  ros__parameters:
    description: "test: 2 HalfCheetah-Vel tasks, 40-step episodes, tiny networks (tens of seconds)"
    out_dir: runs/pipeline/test
    eval_episodes: 6
    status_period_s: 5.0
    stall_timeout_s: 120.0
    node_start_timeout_s: 120.0
    final_returns_wait_s: 0.5
simulator:
  ros__parameters:
    mode: lockstep
    task_file: ""
    family: halfcheetah_vel
    num_tasks: 2
    sample_seed: -1
    horizon: 40
    seed: 0
    switch_settle_s: 0.05
collector:
  ros__parameters:
    profile: test
    steps_per_task: 240
    warmup_steps: 60
    seed: 0
    max_tasks: 2
    log_period_s: 30.0
recorder:
  ros__parameters:
    output_dir: runs/continual/datasets
    drain_timeout_s: 0.5
learner:
  ros__parameters:
    method: cugro
    config: test
    checkpoint_dir: runs/continual/checkpoints
    dataset_roots: [runs/continual/datasets]
    sequence_length: 2
eval:
  simulator:
    ros__parameters:
      mode: lockstep
      task_file: ""
      family: halfcheetah_vel
      num_tasks: 2
      sample_seed: -1
      horizon: 40
      seed: 1000                # evaluation episode e is reset with seed 1000 + e (as `cugro evaluate`)
      switch_settle_s: 0.05
      publish_clock: false      # /clock belongs to the collection simulator
  policy:
    ros__parameters:
      seed: 1000
      checkpoint_roots: [runs/continual/checkpoints]
