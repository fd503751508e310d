# Ant-Dir: goal directions in the plane (radians).
description: Ant-Dir, four axis directions and the diagonal
family: ant_dir
horizon: 200
tasks:
  - params: {goal_direction: 0.0}
  - params: {goal_direction: 1.5707963267948966}
  - params: {goal_direction: 3.141592653589793}
  - params: {goal_direction: 4.71238898038469}
  - params: {goal_direction: 0.7853981633974483}
