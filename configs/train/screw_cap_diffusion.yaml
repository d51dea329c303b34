# Diffusion Policy on cap screwing (DDIM, 10 inference steps). Defaults live in bimanual/train.py.
task: screw_cap
obs_mode: state
policy:
  type: diffusion
  n_obs_steps: 2
  # 16-step (0.32 s) horizon, executing the first 4 (0.08 s) before re-planning: the turn / regrasp
  # cycles repeat with small differences, so closed-loop re-planning keeps the policy on the right cycle.
  horizon: 16
  n_action_steps: 4
batch_size: 64
steps: 30000
