# Diffusion Policy on humanoid carrying (h1_2). Defaults live in bimanual/train.py.
task: carry
obs_mode: state
policy:
  type: diffusion
  # short horizon and 2 executed steps: the balance loop must close quickly (see walk_diffusion.yaml);
  # two observations give the velocities' trend
  n_obs_steps: 2
  horizon: 16
  n_action_steps: 2
batch_size: 64
steps: 25000
