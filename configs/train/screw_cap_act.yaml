# ACT on cap screwing. Defaults live in bimanual/train.py; this preset states only what differs.
# State mode (default) trains on a CPU; --obs_mode=pixels feeds the cameras instead (meant for GPUs).
task: screw_cap
obs_mode: state
policy:
  type: act
  # Short chunks for precision: the cap must come down within 1.2 mm of the neck's axis and each wrist
  # turn / regrasp is ~0.2-0.7 s (10-35 steps); a 0.5 s chunk spans one such piece of motion.
  chunk_size: 25
  # Re-plan every 5 steps (0.1 s): the thread angle and depth in the env state tell how far the cap has
  # turned, and the next turn's size depends on it.
  n_action_steps: 5
  # Scripted demos are unimodal given the state; the VAE's latent only adds noise here.
  use_vae: false
# ~720-step episodes with five near-identical turn cycles: more updates than cube transfer.
steps: 30000
