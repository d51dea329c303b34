"""PPO fine-tuning (and from-scratch PPO) on sim_tasks envs through rsl-rl-lib (``bimanual-ppo``).

- :mod:`bimanual.rl.vec_env`: :class:`SimVecEnv`, N ``BimanualEnv`` copies as an rsl-rl ``VecEnv``
  (state observations with a frame history, auto-reset, per-episode stats in ``extras``).
- :mod:`bimanual.rl.models`: :class:`ClosedLoopActor`, the PPO actor that *is* a trained ``closed_loop``
  policy (same network, its normalization and observation history), and :class:`AnchoredPPO`, rsl-rl's PPO
  with a behaviour-cloning anchor to the starting policy and a critic warm-up.
- :mod:`bimanual.rl.run`: the run (``PPORunConfig``, ``run_ppo``): presets, checkpoints (rsl-rl state and a
  lerobot ``closed_loop`` checkpoint ``bimanual-eval`` evaluates), the per-iteration log, atomic output.
"""
