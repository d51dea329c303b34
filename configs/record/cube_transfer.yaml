# bimanual-record preset: cube transfer demos as in the ACT paper's sim task (50 episodes, 3 cameras).
# Use with `bimanual-record --config configs/record/cube_transfer.yaml`; command-line flags override keys.
task: cube_transfer
embodiment: aloha
episodes: 50
workers: 2
repo_id: local/cube_transfer
cameras: top,left_wrist,right_wrist
image_size: 240x320
noise: 0.0
vcodec: h264
