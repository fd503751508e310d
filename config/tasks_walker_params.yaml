# Walker2D-Params: the generator form. Each task rescales body_mass, body_inertia, dof_damping
# and geom_friction element-wise by 1.5^u; without sample_seed the family's reference list
# (u drawn with seed 2024) is used; with `sample_seed: N` num_tasks tasks are drawn with seed N.
description: Walker2D-Params, the family's reference tasks
family: walker_params
num_tasks: 5
horizon: 200
