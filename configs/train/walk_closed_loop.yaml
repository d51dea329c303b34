# Closed-loop MLP (policy plugin closed_loop) on humanoid walking (h1_2): one action per 50 Hz step from
# the last 4 observations (80 ms). Every policy default lives in ClosedLoopConfig; this states the run.
task: walk
obs_mode: state
policy:
  type: closed_loop
  n_obs_steps: 4
  chunk_size: 1
  n_action_steps: 1
  backbone: mlp
  hidden_dim: 512
  n_layers: 3
# an MLP step is cheap; large batches use the CPU better than many small steps
batch_size: 256
steps: 5000
