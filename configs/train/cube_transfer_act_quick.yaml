# The quickstart's ACT: cube_transfer_act.yaml trained for minutes instead of an hour.
# 3000 steps at lr 3e-4 (the full preset: 20000 at 1e-4). Measured on 50 demos, 50 evaluation episodes
# (seeds from 1000000): lr 3e-4 -> 98% (49/50); lr 1e-4 at the same 3000 steps -> 74% (37/50).
task: cube_transfer
obs_mode: state
policy:
  type: act
  chunk_size: 50
  # Re-plan every 10 steps (0.2 s) instead of running whole 1 s chunks open loop: the cube is small.
  n_action_steps: 10
  # Scripted demos are unimodal given the state; the VAE's latent only adds noise here.
  use_vae: false
  # A short run wants a larger step; the cosine decay (bimanual/train.py) still ends it small.
  optimizer_lr: 3.0e-4
steps: 3000
