# Mixture of experts (policy plugin moe) on parkour courses (h1_2, state mode: proprioception, base velocity
# and the height scan): a shared MLP backbone (2 x 256) over the last 4 observations, 4 expert heads
# (walk / jump / climb / land; 1 hidden layer of 256), a gate (1 hidden layer of 64) routing each step to
# its top 2 heads, the Switch-Transformer load-balancing term at weight 0.01 (against a collapse onto one
# head) and the per-sample gate entropy at 0.01 (against a gate that stays uniform). Every policy default
# lives in MoEConfig; configs/train/parkour_mlp_equal.yaml is the MLP with as many active parameters.
task: parkour
obs_mode: state
policy:
  type: moe
  n_obs_steps: 4
  chunk_size: 1
  n_action_steps: 1
  backbone: mlp
  backbone_dim: 256
  backbone_layers: 2
  n_experts: 4
  expert_hidden_dim: 256
  expert_layers: 1
  gate_hidden_dim: 64
  top_k: 2
  gate_noise_std: 0.1
  balance_loss: switch
  balance_weight: 0.01
  sharpness_weight: 0.01
batch_size: 256
steps: 3000
