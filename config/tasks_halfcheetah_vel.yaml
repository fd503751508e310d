# HalfCheetah-Vel: the CuGRO reference goal velocities (m/s), in the order the tasks arrive.
# Used by the simulator (`-p task_file:=tasks_halfcheetah_vel.yaml`); format: cugro_ros/core/task_sequence.py.
description: HalfCheetah-Vel, reference goals of the CuGRO code
family: halfcheetah_vel
horizon: 200
tasks:
  - params: {goal_velocity: 0.075}
  - params: {goal_velocity: 0.45}
  - params: {goal_velocity: 0.825}
  - params: {goal_velocity: 1.2}
  - params: {goal_velocity: 1.575}
