# Diffusion Policy on humanoid walking (h1_2). Defaults live in bimanual/train.py.
task: walk
obs_mode: state
policy:
  type: diffusion
  n_obs_steps: 2
  # short horizon and 2 executed steps: the balance loop must close quickly (see walk_act.yaml)
  horizon: 16
  n_action_steps: 2
batch_size: 64
steps: 25000
