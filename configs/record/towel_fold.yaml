# bimanual-record preset: half-fold towel demos (50 episodes, 3 cameras at 240x320).
# Use with `bimanual-record --config configs/record/towel_fold.yaml`; command-line flags override keys,
# e.g. `--task-option fold_type='"triangle"'` (and another --repo-id / --root) for the triangle fold.
task: towel_fold
embodiment: aloha
episodes: 50
workers: 2
repo_id: local/towel_fold
cameras: top,left_wrist,right_wrist
image_size: 240x320
noise: 0.0
vcodec: h264
task_options:
  fold_type: half
