# Diffusion Policy on towel folding (DDIM, 10 inference steps). Defaults live in bimanual/train.py.
task: towel_fold
obs_mode: state
policy:
  type: diffusion
  n_obs_steps: 2
  # A longer horizon than cube transfer (16): 0.64 s of a fold, so a prediction spans a whole
  # lift or swing-over segment (a multiple of 8 for the U-Net's three down-samplings).
  horizon: 32
  n_action_steps: 16
batch_size: 64
steps: 25000
