# PPO fine-tuning (bimanual-ppo, rsl-rl-lib) of a closed_loop walking policy, e.g. a bimanual-dagger round:
#   bimanual-ppo --policy.path=RUN --config configs/rl/walk_ppo.yaml --num_envs 8 --iterations 500 --output_dir OUT
# The actor is the checkpoint's own network, normalization and n_obs_steps history; PPO works on the walk
# task's reward terms (sim_tasks/tasks/locomotion.py). Keys not given here take bimanual.rl.run.PRESET_DEFAULTS.
task: walk
# transitions per iteration = num_steps_per_env x --num_envs
num_steps_per_env: 48
save_interval: 25
env:
  # legged_gym scales reward terms by the control period (0.02 s): returns, and so the critic's targets,
  # stay near 1 (a fall's -200 becomes -4); the log reports rewards in the env's own units
  reward_scale: 0.02
actor:
  type: closed_loop
  # Gaussian around the policy's mean, in normalized action units (units of the demos' per-joint action
  # std); fixed, so the entropy bonus has no gradient and exploration cannot grow into falls. Measured with
  # the DAgger round-5 walker held frozen (8 envs, 15k steps): std 0.1 fell in 11 of 17 episodes, 0.03 in
  # 2 of 25 (its deterministic evaluation: 1 in 50)
  init_std: 0.03
  learn_std: false
  std_type: log
critic:
  type: mlp
  hidden_dims: [512, 256, 128]
  activation: elu
  obs_normalization: true
algorithm:
  # the product's PPO numbers (issue 15)
  learning_rate: 1.0e-4
  num_learning_epochs: 5
  num_mini_batches: 4
  clip_param: 0.2
  entropy_coef: 0.01
  value_loss_coef: 1.0
  max_grad_norm: 1.0
  gamma: 0.99
  lam: 0.95
  # lr 1e-4 is the start: rsl-rl's KL-adaptive schedule divides it by 1.5 while the mini-batch KL is above
  # 2 x desired_kl (floor 1e-5) and multiplies it by 1.5 below half. Measured from the DAgger round-5 walker
  # (8 envs, 20-25 min, 20 evaluation episodes; README, bimanual-ppo): a fixed 1e-4 moved the policy out of
  # balance within a few iterations (falls 0 -> 10 of 20), adaptive kept it close (0 -> 3 of 20)
  schedule: adaptive
  desired_kl: 0.01
  # behaviour-cloning anchor: + bc_coef * E[ sum_j (mu_j - mu_ref_j)^2 ] (normalized action units) to the
  # starting policy's mean on the same observations; with 1.0 a drift of 0.1 (demo std) in each of the 27
  # joints costs 0.27, several times PPO's typical surrogate loss (~0.05)
  bc_coef: 1.0
  # the actor stays frozen while a fresh critic learns the policy's values
  critic_warmup_iterations: 20
