# CuGRO learner, `test` profile: tiny networks and a few steps, so a 2-task run takes seconds.
# Only for unit tests and smoke runs; the numbers it reaches mean nothing.
seed: 0
max_tasks: 4
torch_threads: 1
log_every: 10
behavior:
  net: {widths: [32, 16], embed_dim: 16, fourier_features: 8}
  lr: 1.0e-3
  batch_size: 64
  steps: 30
state:
  net: {widths: [32, 16], embed_dim: 16, fourier_features: 8}
  lr: 1.0e-3
  batch_size: 64
  steps: 30
critic:
  hidden_dim: 32
  num_layers: 3
  lr: 1.0e-3
  batch_size: 64
  steps: 60
replay:
  pseudo_ratio: 0.5
  solver: dpm_solver_3
  steps: 6
  batch_size: 256
acting:
  solver: dpmpp_2m
  steps: 4
  num_candidates: 8
  num_selected: 2
evaluation:
  episodes: 2
