# Reference backbone: `tracs fit --config configs/reference.yaml` trains it,
# `tracs test --config configs/reference.yaml --model.checkpoint_path <best.ckpt>` tests it.
# Data: generate with `tracs sim generate --out data/sim --num-scenarios 3000 --seed 0`.
seed_everything: 0
trainer:
  max_epochs: 10
  accelerator: auto
  devices: 1
  log_every_n_steps: 20
  gradient_clip_val: 5.0
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/bMinFDE6/overall
        mode: min
        filename: best
        save_last: true
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args:
        logging_interval: epoch
model:
  backbone:
    class_path: backbones.reference.ReferenceForecaster
    init_args:
      num_modes: 6
      hidden_dim: 128
  hooks:
    focal_embedding: focal_head_in
    scene_embedding: scene_pool
    mode_logits: mode_head
  trainable: true
  learning_rate: 0.001
  weight_decay: 0.0001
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
  wandb: true
  tensorboard: false
