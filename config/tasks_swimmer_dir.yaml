# Swimmer-Dir: the CuGRO reference goal directions (radians, taken mod 2 pi).
description: Swimmer-Dir, reference directions of the CuGRO code
family: swimmer_dir
horizon: 200
tasks:
  - params: {goal_direction: 1.2034}
  - params: {goal_direction: 3.6166}
  - params: {goal_direction: 5.4289}
  - params: {goal_direction: 0.4711146928204135}   # 6.7543 - 2 pi
  - params: {goal_direction: 1.9711146928204144}   # 8.2543 - 2 pi
