# ACT on pouring. Defaults live in bimanual/train.py; this preset states only what differs.
# State mode (default) trains on a CPU; --obs_mode=pixels feeds the cameras instead (meant for GPUs).
task: pour
obs_mode: state
policy:
  type: act
  # An episode is 15 s (760 steps); the slow parts (tilt steps of ~1 s, a 1.5 s hold) span 50-75
  # steps, so a 1 s chunk sees a whole tilt step at once.
  chunk_size: 50
  # Re-plan every 10 steps (0.2 s): the water summary in the env state (fractions in pitcher / cup)
  # changes during the pour, and the lip must stay over a cup whose grasp may have settled differently.
  n_action_steps: 10
  # Scripted demos are unimodal given the state; the VAE's latent only adds noise here.
  use_vae: false
steps: 20000
