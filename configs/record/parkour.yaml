# bimanual-record preset: parkour demos from the privileged teacher (h1_2 humanoid; planned footholds walked by
# the ZMP controller) on stairs at difficulty 0.2 (10 of 10 in the benchmark; README "Parkour task"), state
# only: the observation holds the locomotion values, the base velocity and the 17 x 11 height scan, plus the
# noise-free scan for distillation. Use with `bimanual-record --config configs/record/parkour.yaml`; flags
# override keys, e.g. `--terrain gaps --difficulty 0.2` (and another --repo-id / --root). Failed crossings are
# dropped.
task: parkour
embodiment: h1_2
episodes: 50
workers: 2
repo_id: local/parkour
cameras: none
image_size: 240x320
noise: 0.0
vcodec: h264
task_options:
  terrain: stairs
  difficulty: 0.2
  privileged_scan: true
