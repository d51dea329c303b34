# bimanual-record preset: parkour demos for a student: the scan in the observation is noisy (2 cm per point,
# 2 cm per scan) and two control steps late, the true scan follows it for the auxiliary estimator's target,
# and the head depth camera (64 x 64, metres) is in the observation too. Teacher as parkour.yaml; one
# segment a course (one staircase up and down: the whole skill in half the steps) and DART noise of 0.03
# rad on the executed actions (the labels stay the teacher's): BC on these demos reached 71% of the course
# where 20 clean demos of two-segment courses reached 7% (README "Parkour student").
# Use with `bimanual-record --config configs/record/parkour_student.yaml`; flags override keys.
task: parkour
embodiment: h1_2
episodes: 50
workers: 2
repo_id: local/parkour_student
cameras: none
image_size: 240x320
noise: 0.0
action_noise: 0.03
vcodec: h264
task_options:
  terrain: stairs
  difficulty: 0.2
  segments: 1
  privileged_scan: true
  scan_noise_std_m: 0.02
  scan_offset_std_m: 0.02
  scan_delay_steps: 2
  depth_camera: true
  depth_size: 64
