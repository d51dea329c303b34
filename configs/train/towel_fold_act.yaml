# ACT on towel folding. Defaults live in bimanual/train.py; this preset states only what differs.
# State mode (default): observation.state + the towel's corners / edge midpoints / tool points / grasp flags.
# The fold type comes from the dataset's recording (task_options in its meta).
task: towel_fold
obs_mode: state
policy:
  type: act
  # Long chunks suit folding: one fold (pinch, lift, swing over, lay) lasts ~2.5 s and both arms must
  # stay in step through it, so each chunk covers 2 s of the motion ...
  chunk_size: 100
  # ... re-planned every 0.5 s: the towel's corners are in the observation and a re-plan corrects a
  # grasp that did not engage (the gripper only ties the cloth when the corner is between the fingers).
  n_action_steps: 25
  # Scripted demos are unimodal given the state; the VAE's latent only adds noise here.
  use_vae: false
steps: 20000
