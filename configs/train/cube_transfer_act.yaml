# ACT on cube transfer. Defaults live in bimanual/train.py; this preset states only what differs.
# State mode (default) trains on a CPU; --obs_mode=pixels feeds the cameras instead (meant for GPUs).
task: cube_transfer
obs_mode: state
policy:
  type: act
  chunk_size: 50
  n_action_steps: 50
steps: 4000
