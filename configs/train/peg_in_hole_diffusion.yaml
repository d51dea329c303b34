# Diffusion Policy on peg in hole (DDIM, 10 inference steps). Defaults live in bimanual/train.py.
task: peg_in_hole
obs_mode: state
policy:
  type: diffusion
  n_obs_steps: 2
  # 16-step (0.32 s) horizon, executing the first 4 (0.08 s) before re-planning: precision near the
  # hole matters more than smoothness.
  horizon: 16
  n_action_steps: 4
batch_size: 64
steps: 25000
