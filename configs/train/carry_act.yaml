# ACT on humanoid carrying (h1_2). Defaults live in bimanual/train.py; this preset states only what differs.
# State mode: proprioception + the 61 locomotion values (wrist forces feel the payload) + the payload's
# position relative to the pelvis (environment_state).
task: carry
obs_mode: state
policy:
  type: act
  # as walk_act.yaml: 0.5 s chunks re-planned every 2 steps (40 ms), since balance with the payload ahead
  # of the body needs feedback at nearly the control rate; the arms hold one pose, so nothing longer is
  # needed for them
  chunk_size: 25
  n_action_steps: 2
  # Scripted demos are unimodal given the state; the VAE's latent only adds noise here.
  use_vae: false
steps: 20000
