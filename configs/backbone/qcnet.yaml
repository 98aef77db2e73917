# QCNet from your checkout of ZikangZhou/QCNet (docs/backbones.md, "QCNet"):
#   export TRACS_QCNET_ROOT=/path/to/QCNet
#   tracs test    --config configs/backbone/qcnet.yaml --model.checkpoint_path /path/to/QCNet_AV2.ckpt
#   tracs predict --config configs/backbone/qcnet.yaml --config configs/predict.yaml --model.checkpoint_path ...
# configs/backbone/{demo,polaris}.yaml differ from this file only in the `model` section.
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1
  callbacks:
    - class_path: tracs_plugins.lightning.callback.TraCSCallback
      init_args:
        rules: all
        scoring_workers: 2
model:
  backbone:
    class_path: backbones.qcnet.QCNetForecaster
    init_args:
      upstream_root: null              # null: $TRACS_QCNET_ROOT
      preprocess_cache_dir: data/qcnet_cache
  adapter:
    class_path: backbones.qcnet.QCNetAdapter
  hooks:                               # the refined mode queries entering the mode-score head
    focal_embedding: decoder.to_pi:input
    scene_embedding: decoder.to_pi:input
  trainable: false
data:
  root: data/av2
  batch_size: 4
  num_workers: 1
  num_history_steps: 50     # the time axis, stated once: linked to the backbone's arguments
  num_future_steps: 60
  dt: 0.1
tracking:
  save_dir: runs
  project: tracs
