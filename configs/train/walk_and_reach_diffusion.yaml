# Diffusion Policy on humanoid walk-and-reach (h1_2). Defaults live in bimanual/train.py.
task: walk_and_reach
obs_mode: state
policy:
  type: diffusion
  # two observations give the velocities' trend; a 16-step (0.32 s) horizon with 2 executed steps keeps
  # the balance loop closed at nearly the control rate (see walk_diffusion.yaml)
  n_obs_steps: 2
  horizon: 16
  n_action_steps: 2
batch_size: 64
# 900-step episodes: more frames than walk, so more steps
steps: 35000
