# Constant-velocity baseline: the reference config with only `model.backbone` swapped.
# `tracs test --config configs/constant_velocity.yaml` (no training: nothing to learn).
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1
model:
  backbone:
    class_path: backbones.constant_velocity.ConstantVelocityForecaster
    init_args:
      velocity_window: 5
  hooks:
    focal_embedding: focal_head_in
    scene_embedding: scene_pool
    mode_logits: mode_head
data:
  root: data/sim
  batch_size: 32
  num_workers: 1
  num_history_steps: 50     # the time axis, stated once: linked to the backbone's arguments
  num_future_steps: 60
  dt: 0.1
  cache_dir: data/feature_cache
tracking:
  save_dir: runs
  project: tracs
