# ACT on humanoid walking (h1_2). Defaults live in bimanual/train.py; this preset states only what differs.
task: walk
obs_mode: state
policy:
  type: act
  # 0.5 s chunks, re-planned every 2 steps (40 ms): balance needs feedback at nearly the control rate,
  # open-loop chunks of a whole step would fall.
  chunk_size: 25
  n_action_steps: 2
  use_vae: false
steps: 20000
