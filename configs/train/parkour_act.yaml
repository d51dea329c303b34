# ACT on parkour courses (h1_2, state mode: proprioception plus the height scan in the environment state).
# Same closed-loop settings as walk_act.yaml: balance needs feedback at nearly the control rate.
# A behaviour-cloning baseline for the distilled student (issue "Humanoid parkour"); not yet benchmarked.
task: parkour
obs_mode: state
policy:
  type: act
  chunk_size: 25
  n_action_steps: 2
  use_vae: false
steps: 20000
