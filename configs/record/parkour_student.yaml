# bimanual-record preset: parkour demos for a student: the scan in the observation is noisy (2 cm per point,
# 2 cm per scan) and two control steps late, the true scan follows it for the auxiliary estimator's target,
# and the head depth camera (64 x 64, metres) is in the observation too. Teacher and courses as parkour.yaml.
# Use with `bimanual-record --config configs/record/parkour_student.yaml`; flags override keys.
task: parkour
embodiment: h1_2
episodes: 50
workers: 2
repo_id: local/parkour_student
cameras: none
image_size: 240x320
noise: 0.0
vcodec: h264
task_options:
  terrain: stairs
  difficulty: 0.2
  privileged_scan: true
  scan_noise_std_m: 0.02
  scan_offset_std_m: 0.02
  scan_delay_steps: 2
  depth_camera: true
  depth_size: 64
