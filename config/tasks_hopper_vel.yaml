# Hopper-Vel: five goal velocities in [0, 1] m/s; an episode also ends when the hopper falls.
description: Hopper-Vel, evenly spaced goals
family: hopper_vel
horizon: 200
tasks:
  - params: {goal_velocity: 0.1}
  - params: {goal_velocity: 0.3}
  - params: {goal_velocity: 0.5}
  - params: {goal_velocity: 0.7}
  - params: {goal_velocity: 0.9}
