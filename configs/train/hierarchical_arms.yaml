# Hierarchical controller, phase 2 (scripts/bench_hierarchical.py): the arm policy with the legs frozen,
# on any walking task (walk, carry, walk_and_reach: walk_and_reach unless --task=NAME says another). The
# legs come from a phase-1 run: --policy.legs_from=RUN (weights and their normalization, unchanged).
task: walk_and_reach
obs_mode: state
policy:
  type: hierarchical
  n_obs_steps: 4
  arm_obs_steps: 1
  arm_hidden_dim: 256
  arm_layers: 3
  train_parts: arms
batch_size: 256
steps: 1500
