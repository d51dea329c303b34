# ACT on cube transfer. Defaults live in bimanual/train.py; this preset states only what differs.
# State mode (default) trains on a CPU; --obs_mode=pixels feeds the cameras instead (meant for GPUs).
task: cube_transfer
obs_mode: state
policy:
  type: act
  chunk_size: 50
  # Re-plan every 10 steps (0.2 s) instead of running whole 1 s chunks open loop: the cube is small.
  n_action_steps: 10
  # Scripted demos are unimodal given the state; the VAE's latent only adds noise here.
  use_vae: false
steps: 20000
