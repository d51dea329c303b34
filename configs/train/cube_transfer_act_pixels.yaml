# ACT on cube transfer from the three cameras (top, left_wrist, right_wrist): for a GPU.
# Record with cameras (bimanual-record --cameras top,left_wrist,right_wrist; 240x320 by default).
# lerobot's ACT sizes (dim 512, 4 encoder layers, one ResNet-18 over each image); what differs and why:
task: cube_transfer
obs_mode: pixels
policy:
  type: act
  chunk_size: 50
  # Re-plan every 10 steps (0.2 s), as the state preset: the cube is small.
  n_action_steps: 10
  # Scripted demos are unimodal given the observation; the VAE's latent only adds noise here.
  use_vae: false
  # The ResNet-18 starts from ImageNet weights only where torchvision's cache already holds them
  # (bimanual-train sets pretrained_backbone_weights to null otherwise; nothing is downloaded). Trained
  # from scratch, lerobot's 1e-5 (a fine-tuning rate) barely moves the backbone in a few thousand steps.
  optimizer_lr: 1.0e-4
  optimizer_lr_backbone: 1.0e-4
batch_size: 32
steps: 3000
# video decoding (three frames a sample) is the data loader's cost: one worker per spare CPU core
num_workers: 8
