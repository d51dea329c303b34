# ACT on humanoid walk-and-reach (h1_2). Defaults live in bimanual/train.py; this preset states only what differs.
# State mode: proprioception + the 61 locomotion values + walk target and reach point (environment_state).
task: walk_and_reach
obs_mode: state
policy:
  type: act
  # 0.5 s chunks (one gait step) re-planned every 2 steps (40 ms): the legs need feedback at nearly the
  # control rate to balance (as in walk_act.yaml); the reach at the end is slow (about 2 s), so a 0.5 s
  # chunk still sees where the hand is heading.
  chunk_size: 25
  n_action_steps: 2
  # Scripted demos are unimodal given the state; the VAE's latent only adds noise here.
  use_vae: false
# episodes are 900 steps (18 s), so 50 demos give 45k frames: more steps than walk
steps: 30000
