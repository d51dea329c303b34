# ACT with the left/right arm speed-synchronisation loss (policy plugin act_sync) on cube transfer.
# Same sizes as cube_transfer_act.yaml so the report compares like with like.
task: cube_transfer
obs_mode: state
policy:
  type: act_sync
  chunk_size: 50
  # Re-plan every 10 steps (0.2 s) instead of running whole 1 s chunks open loop: the cube is small.
  n_action_steps: 10
  # Scripted demos are unimodal given the state; the VAE's latent only adds noise here.
  use_vae: false
  sync_loss_weight: 0.1
steps: 20000
