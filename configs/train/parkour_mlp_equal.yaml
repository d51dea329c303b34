# The MLP baseline of configs/train/parkour_moe.yaml (policy plugin closed_loop): an MLP over the same 4
# observations with as many parameters as the MoE runs per step (backbone + gate + its top 2 heads). On
# parkour's state features (27 joint positions + 251 environment values per frame, 27 actions) 3 layers of
# 296 give 513,291 parameters against the MoE's 512,890 active (658,352 in all); scripts/bench_moe.py prints
# both counts and re-derives the width for another dataset's features. Same batch and steps as the MoE.
task: parkour
obs_mode: state
policy:
  type: closed_loop
  n_obs_steps: 4
  chunk_size: 1
  n_action_steps: 1
  backbone: mlp
  hidden_dim: 296
  n_layers: 3
batch_size: 256
steps: 3000
