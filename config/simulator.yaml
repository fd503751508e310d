# Parameters of the `simulator` node (docs/interfaces.md describes each one).
#   ros2 run cugro_ros simulator --ros-args --params-file config/simulator.yaml
# Every value is validated when set; `ros2 param set /simulator task_index 2` switches task.
simulator:
  ros__parameters:
    mode: lockstep              # lockstep | realtime
    rate_hz: 50.0               # realtime only (a float: write 50.0, not 50)
    task_file: tasks_halfcheetah_vel.yaml   # "" to use family/num_tasks/sample_seed instead
    # With a task_file, the three below read the file's sequence once the node runs (another value is refused).
    family: halfcheetah_vel
    num_tasks: 0                # 0: the family's whole reference list
    sample_seed: -1             # -1: reference tasks; >= 0: sample num_tasks tasks with this seed
    horizon: 0                  # 0: as the task file says
    task_index: 0
    seed: 0                     # episode e is reset with seed + e
    clip_actions: false
    switch_settle_s: 0.25
    publish_clock: true
    diagnostics_period_s: 1.0
