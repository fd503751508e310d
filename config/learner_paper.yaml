# CuGRO learner, `paper` profile: the appendix's Tables 5 and 6 (and the reference code where the
# tables are silent). Sized for a GPU; on this 2-core CPU one task would take days.
seed: 0
max_tasks: 8
torch_threads: 0              # torch's default thread count
log_every: 50
diffusion: {beta_min: 0.1, beta_max: 20.0}          # Table 5
behavior:
  net: {widths: [512, 256, 128], embed_dim: 128, fourier_features: 64, fourier_scale: 30.0}
  lr: 1.0e-4                  # Table 5: Adam 1e-4
  batch_size: 4096            # Table 5
  epochs: 600                 # Table 5: over real + pseudo data
  grad_clip: 1.0              # reference code
state:
  net: {widths: [512, 256, 128], embed_dim: 128, fourier_features: 64, fourier_scale: 30.0}
  lr: 1.0e-4
  batch_size: 4096
  epochs: 600
  grad_clip: 1.0
  train_on_final_task: true
critic:
  hidden_dim: 512             # reference code (the appendix text says one layer of 256)
  num_layers: 3
  lr: 1.0e-3                  # reference code; Table 6 says 1e-4
  batch_size: 4096            # Table 6
  epochs: 100                 # Table 6 (the reference code runs K * 100 epochs at task K)
  distill_lambda: 1.0         # reference
  gamma: 0.99
  std_floor: 0.1
  value_iterations: 1         # Table 6
replay:
  pseudo_ratio: 1.0           # reference: N = |D_K| pseudo samples per old task
  solver: dpm_solver_3        # reference: DPM-Solver, order 3
  steps: 100                  # Table 5: 100 diffusion steps
  batch_size: 4096
  regenerate_actions: true    # reference critic.py
acting:
  solver: dpm_solver_3        # the reference acts with the same sampler and steps
  steps: 100
  num_candidates: 32
  alpha: 100.0
  num_selected: 4
precision:                    # ours (the paper trains in fp32): bf16 on a GPU with bf16 support, else fp32
  state: auto
  behavior: auto
  critic: auto
  generation: auto
  relabel: auto
  acting: fp32                # one decision is a few small matmuls: autocast's casts cost more than they save
normalization:
  policy_frame: global
evaluation:
  episodes: 10                # reference
  seed: 1000
