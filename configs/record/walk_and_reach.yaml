# bimanual-record preset: walk_and_reach demos from the scripted whole-body walking expert (h1_2 humanoid), state only
# by default (the policy learns from proprioception + the locomotion observation); add --cameras head for images.
# Use with `bimanual-record --config configs/record/walk_and_reach.yaml`; command-line flags override keys.
task: walk_and_reach
embodiment: h1_2
episodes: 50
workers: 2
repo_id: local/walk_and_reach
cameras: none
image_size: 240x320
noise: 0.0
vcodec: h264
