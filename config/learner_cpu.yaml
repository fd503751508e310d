# CuGRO learner, `cpu` profile (the default): the paper's architecture and optimiser with smaller widths
# and step budgets sized for a CPU: one recipe for every family (the choice and its measurements:
# docs/experiments/cpu-recipe.md).
seed: 0
max_tasks: 8
# One intra-op thread: several learners or the pipeline's nodes share the cores (docs/experiments/performance.md).
torch_threads: 1
log_every: 100
diffusion: {beta_min: 0.1, beta_max: 20.0}
behavior:
  net: {widths: [256, 128, 64], embed_dim: 64, fourier_features: 64, fourier_scale: 30.0}
  lr: 3.0e-4
  batch_size: 256
  # Passes over real + pseudo rows, as the paper sizes it (600 there); the multi-seed entries' budget (docs/experiments/quality.md).
  epochs: 48
  grad_clip: 1.0
  # Ours: mu(a | s, k), the observation does not tell HalfCheetah-Vel's tasks apart (docs/learner.md).
  task_conditioned: true
  # The paper's last iterate (weight averaging, ours, left the final average level: docs/experiments/learner.md).
  ema: 0.0
  # Ours: old tasks' targets from the frozen model, which keeps them better (docs/experiments/learner.md#distilling-the-replayed-rows).
  distill: true
  # Ours: the new task's real rows alone first, which learns the newest task better (docs/experiments/learner.md#the-newest-task-first).
  newest_first_epochs: 48
state:
  net: {widths: [256, 128, 64], embed_dim: 64, fourier_features: 64, fourier_scale: 30.0}
  lr: 3.0e-4
  batch_size: 256
  steps: 3000                 # the multi-seed entries' budget (docs/experiments/quality.md)
  grad_clip: 1.0
  train_on_final_task: false  # skipped on a sequence's known last task (benchmark, `cugro train --final`)
critic:
  hidden_dim: 256
  num_layers: 3
  lr: 1.0e-3
  batch_size: 256
  steps: 8000                 # Swimmer-Dir's first task needs it (docs/experiments/quality.md)
  # Ours: a warm-started critic over-fits at the full budget (docs/experiments/close-tasks.md).
  warm_steps: 4000
  distill_lambda: 1.0
  gamma: 0.99
  std_floor: 0.1
  value_iterations: 1
replay:
  pseudo_ratio: 1.0
  solver: dpm_solver_3
  # Ours: 25 steps, not the paper's 100 (100 was no better at 4x the time: docs/experiments/learner.md).
  steps: 25
  batch_size: 4096
  regenerate_actions: true
acting:
  solver: dpmpp_2m
  steps: 10
  num_candidates: 32
  alpha: 100.0
  num_selected: 4
precision:                    # fp32: every measured result is fp32; bf16 is a host-dependent speed-up
  state: fp32                 # (docs/experiments/performance.md); `auto` picks bf16 where it is native
  behavior: fp32
  critic: fp32
  generation: fp32
  relabel: fp32
  acting: fp32
normalization:
  policy_frame: global
evaluation:
  episodes: 10
  seed: 1000
