# Diffusion Policy (DDIM, 10 inference steps) on cube transfer from the three cameras: for a GPU.
# Record with cameras (bimanual-record --cameras top,left_wrist,right_wrist; 240x320 by default).
# lerobot's Diffusion sizes (UNet 512-1024-2048, one ResNet-18 per camera); what differs and why:
task: cube_transfer
obs_mode: pixels
policy:
  type: diffusion
  n_obs_steps: 2
  horizon: 16
  n_action_steps: 8
  # Diffusion Policy's augmentation: a random 90% crop while training (216x288 of 240x320), the centre
  # crop at inference. Through a resize to the recorded size, so that the crop fits any dataset (a
  # dataset at another size is resized first; scripts/bench_pixels.py sets resize_shape to its size).
  resize_shape: [240, 320]
  crop_ratio: 0.9
  # The clean action sequence instead of the noise: with 10 DDIM steps the state-mode policy never reached
  # the cube predicting epsilon (0/50 after 8000 steps) and reached it 44/50 predicting samples.
  prediction_type: sample
batch_size: 32
steps: 3000
# video decoding (two frames per camera a sample) is the data loader's cost: one worker per spare CPU core
num_workers: 8
