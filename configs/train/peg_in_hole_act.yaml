# ACT on peg in hole. Defaults live in bimanual/train.py; this preset states only what differs.
# State mode (default) trains on a CPU; --obs_mode=pixels feeds the cameras instead (meant for GPUs).
task: peg_in_hole
obs_mode: state
policy:
  type: act
  # Short chunks for precision: the peg has 1.5 mm of play a side, and the insertion itself is ~0.8 s;
  # a 0.5 s chunk keeps the plan close to the measured peg and hole.
  chunk_size: 25
  # Re-plan every 5 steps (0.1 s) so a peg caught on the rim is corrected within a few millimetres.
  n_action_steps: 5
  # Scripted demos are unimodal given the state; the VAE's latent only adds noise here.
  use_vae: false
steps: 20000
