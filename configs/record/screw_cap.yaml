# bimanual-record preset: cap screwing demos (50 episodes, 3 cameras; ~14 s of 17 s used per episode).
# Use with `bimanual-record --config configs/record/screw_cap.yaml`; command-line flags override keys.
# Waypoint noise stays 0: the cap's skirt clears the neck by 1.2 mm, so noise above ~1 mm on the
# carry targets makes the cap land on the rim instead of the thread.
task: screw_cap
embodiment: aloha
episodes: 50
workers: 2
repo_id: local/screw_cap
cameras: top,left_wrist,right_wrist
image_size: 240x320
noise: 0.0
vcodec: h264
