# CuGRO learner, `cpu` profile (the default): a 4-task HalfCheetah-Vel sequence (25k-transition
# datasets of `cugro collect --profile cpu`) in about an hour for `cugro` on this 2-core machine with
# one torch thread. The paper's architecture and optimiser, smaller widths and a fixed step budget;
# the baselines cost less (no state model, no generation). See docs/experiments/learner.md for the sizing.
seed: 0
max_tasks: 8
# One intra-op thread: several learners (benchmark seeds) or the pipeline's nodes share these 2 cores.
# A learner alone on them trains 1.27x faster with `--set torch_threads=2` (per phase 1.24-1.35x, replay
# generation 2.3x; same weights at a fixed thread count, not across counts): docs/experiments/performance.md, "Precision".
torch_threads: 1
log_every: 100
diffusion: {beta_min: 0.1, beta_max: 20.0}
behavior:
  net: {widths: [256, 128, 64], embed_dim: 64, fourier_features: 64, fourier_scale: 30.0}
  lr: 3.0e-4
  batch_size: 256
  # Passes over real + pseudo rows, as the paper sizes it (600 there): 11.7k steps on the first
  # 25k-row task, 47k on the fourth (25k real + 3 x 25k pseudo). A fixed 15k steps per task gave
  # the later tasks' union ever fewer passes (docs/experiments/learner.md, "Sizing the behavior model").
  epochs: 120
  grad_clip: 1.0
  # mu(a | s, k) instead of the paper's mu(a | s): on HalfCheetah-Vel the observation does not tell the
  # tasks apart, and an unconditioned model of the union learned each new task poorly at this budget
  # (docs/learner.md, "Task-conditioned behavior model"). `paper` keeps the paper's mu(a | s).
  task_conditioned: true
  # The last iterate, as the paper. An average of the weights (0.999, ours) cut the replayed task's drift
  # and kept HalfCheetah task 1 better over 3 seeds, but left the final average level (-0.005, 95 %
  # [-0.072, +0.062]): docs/experiments/learner.md, "Weight averaging".
  ema: 0.0
  # The paper's targets on replayed rows. Distilling them on the previous model's noise prediction (ours)
  # kept HalfCheetah task 1 on every seed (+0.145, 95 % [+0.083, +0.206]) at 48 epochs, but the final average
  # gained within its interval (+0.034, [-0.025, +0.093]; gap closed 0.797 over 5 seeds), the newest task lost
  # 0.030, and Swimmer-Dir was level (-0.007, [-0.093, +0.079]); so not the default: docs/experiments/learner.md,
  # "Distilling the replayed rows".
  distill: false
state:
  net: {widths: [256, 128, 64], embed_dim: 64, fourier_features: 64, fourier_scale: 30.0}
  lr: 3.0e-4
  batch_size: 256
  steps: 12000
  grad_clip: 1.0
  train_on_final_task: false  # skipped on a sequence's known last task (benchmark, `cugro train --final`)
critic:
  hidden_dim: 256
  num_layers: 3
  lr: 1.0e-3
  batch_size: 256
  steps: 10000                # about 100 epochs over a 25k dataset
  warm_steps: null            # ours: steps of every later task's warm critic; null = steps (docs/learner.md)
  distill_lambda: 1.0
  gamma: 0.99
  std_floor: 0.1
  value_iterations: 1
replay:
  pseudo_ratio: 1.0
  solver: dpm_solver_3
  # 25, not the paper's 100: over 3 learner seeds on HalfCheetah-Vel 100 steps scored -0.016 (paired 95 %
  # interval [-0.069, +0.038]) at 4x the generation time; the one earlier single-seed gain (+0.027) did not
  # hold up (docs/experiments/learner.md, "Sizing the replay sampler"; docs/results/halfcheetah_vel_replay100_seeds/).
  steps: 25
  batch_size: 4096
  regenerate_actions: true
acting:
  solver: dpmpp_2m
  steps: 10
  num_candidates: 32
  alpha: 100.0
  num_selected: 4
precision:                    # fp32: on an AVX2-only host bf16 ran 10x slower (emulated), on an AVX512-BF16
  state: fp32                 # host 1.4x faster (docs/experiments/performance.md, "Precision"); every committed result is fp32
  behavior: fp32              # and bf16's quality was checked for the behaviour model only (level over 3 seeds,
                              # a screen; docs/experiments/performance.md, "Precision"). `auto` picks bf16 where it is native.
  critic: fp32
  generation: fp32
  relabel: fp32
  acting: fp32
normalization:
  policy_frame: global
evaluation:
  episodes: 10
  seed: 1000
