# Parkour student (policy plugin closed_loop) distilled from the privileged teacher (h1_2): one action per
# 50 Hz step from the last 4 observations of proprioception and the noisy, delayed height scan, with the
# auxiliary terrain estimator: a head on the last hidden layer estimates the true scan (the dataset's
# `scan_truth_*` values of observation.environment_state, recorded by configs/record/parkour_student.yaml),
# MSE to the truth x aux_loss_weight. The true scan and the depth image (when recorded) are never inputs.
# BC on the teacher's demos, then `bimanual-dagger` rounds (README "Parkour student").
task: parkour
obs_mode: state
policy:
  type: closed_loop
  n_obs_steps: 4
  chunk_size: 1
  n_action_steps: 1
  backbone: mlp
  hidden_dim: 512
  n_layers: 3
  aux_target: scan_truth_
  aux_loss_weight: 1.0
  env_state_exclude: [depth_]
batch_size: 256
steps: 4000
