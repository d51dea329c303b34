# ACT with the left/right arm speed-synchronisation loss (policy plugin act_sync) on cube transfer.
# Same sizes as cube_transfer_act.yaml so the report compares like with like.
task: cube_transfer
obs_mode: state
policy:
  type: act_sync
  chunk_size: 50
  n_action_steps: 50
  sync_loss_weight: 0.1
steps: 4000
