# PPO from scratch on the parkour task (bimanual-ppo, rsl-rl-lib) with the product's configuration (issue 15):
# a recurrent (LSTM) actor-critic with [512, 256, 128] heads, lr 1e-4, 5 epochs, 4 mini-batches, clip 0.2,
# entropy 0.01, value coefficient 1.0, grad norm 1.0, gamma 0.99, lambda 0.95.
#   bimanual-ppo --config configs/rl/parkour_ppo.yaml --num_envs 4096 --device cuda --iterations 10000 --output_dir OUT
# From scratch this needs 1e8-1e9 env steps (published recipes): a GPU / cluster job, see the README.
task: parkour
num_steps_per_env: 24
save_interval: 50
env:
  task_options: {terrain: mixed, difficulty: 0.1}
  # legged_gym's action: home pose + 0.25 x the actor's output (rad)
  action_scale: 0.25
  reward_scale: 0.02
actor:
  type: rnn
  rnn_type: lstm
  rnn_hidden_dim: 256
  rnn_num_layers: 1
  hidden_dims: [512, 256, 128]
  activation: elu
  obs_normalization: true
  init_std: 1.0
  learn_std: true
  std_type: scalar
critic:
  type: rnn
  rnn_type: lstm
  rnn_hidden_dim: 256
  rnn_num_layers: 1
  hidden_dims: [512, 256, 128]
  activation: elu
  obs_normalization: true
algorithm:
  learning_rate: 1.0e-4
  num_learning_epochs: 5
  num_mini_batches: 4
  clip_param: 0.2
  entropy_coef: 0.01
  value_loss_coef: 1.0
  max_grad_norm: 1.0
  gamma: 0.99
  lam: 0.95
  schedule: fixed
  bc_coef: 0.0
