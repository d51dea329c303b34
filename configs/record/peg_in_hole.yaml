# bimanual-record preset: peg-in-hole demos (50 episodes, 3 cameras; ~8 s of 9 s used per episode).
# Use with `bimanual-record --config configs/record/peg_in_hole.yaml`; command-line flags override keys.
# Waypoint noise stays 0: the hole's clearance is 1.5 mm a side.
task: peg_in_hole
embodiment: aloha
episodes: 50
workers: 2
repo_id: local/peg_in_hole
cameras: top,left_wrist,right_wrist
image_size: 240x320
noise: 0.0
vcodec: h264
