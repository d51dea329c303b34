# Diffusion Policy on pouring (DDIM, 10 inference steps). Defaults live in bimanual/train.py.
task: pour
obs_mode: state
policy:
  type: diffusion
  n_obs_steps: 2
  # 32 steps (0.64 s) of prediction, 16 executed: pouring is slow and smooth (min-jerk tilts of
  # ~1 s), so a longer horizon than cube transfer's 16 costs little and keeps each tilt step coherent.
  horizon: 32
  n_action_steps: 16
batch_size: 64
steps: 25000
