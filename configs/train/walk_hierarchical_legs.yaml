# Hierarchical controller, phase 1 (scripts/bench_hierarchical.py): the leg policy alone on `walk` with
# the arms reaching (arm_task reach: the expert's arms move, so the legs learn to balance arm motion).
# The arm policy is built but not trained (train_parts legs); every policy default lives in
# HierarchicalConfig (bimanual/policies/hierarchical). Use on a walk dataset recorded with --arm-task reach.
task: walk
obs_mode: state
policy:
  type: hierarchical
  n_obs_steps: 4
  leg_hidden_dim: 512
  leg_layers: 3
  train_parts: legs
batch_size: 256
steps: 2000
