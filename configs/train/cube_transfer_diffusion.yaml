# Diffusion Policy on cube transfer (DDIM, 10 inference steps). Defaults live in bimanual/train.py.
task: cube_transfer
obs_mode: state
policy:
  type: diffusion
  n_obs_steps: 2
  horizon: 16
  n_action_steps: 8
batch_size: 64
steps: 25000
