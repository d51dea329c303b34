# bimanual-record preset: pouring demos (50 episodes, 3 cameras). 60 water particles by default.
# Use with `bimanual-record --config configs/record/pour.yaml`; command-line flags override keys.
task: pour
embodiment: aloha
episodes: 50
workers: 2
repo_id: local/pour
cameras: top,left_wrist,right_wrist
image_size: 240x320
noise: 0.0
vcodec: h264
