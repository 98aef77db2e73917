# Polaris from your checkout of LogosRoboticsGroup/Polaris, either branch (docs/backbones.md, "Polaris"):
#   export TRACS_POLARIS_ROOT=/path/to/Polaris          # master (Mamba) or wo_mamba (natten 0.17)
#   tracs test    --config configs/backbone/polaris.yaml --model.checkpoint_path /path/to/Polaris.ckpt
#   tracs predict --config configs/backbone/polaris.yaml --config configs/predict.yaml --model.checkpoint_path ...
# CPU without mamba_ssm / natten 0.17: add --model.backbone.init_args.cpu_kernels true.
# configs/backbone/{qcnet,demo}.yaml differ from this file only in the `model` section.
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
    class_path: backbones.polaris.PolarisForecaster
    init_args:
      upstream_root: null              # null: $TRACS_POLARIS_ROOT
      model_config: null               # null: conf/model/model_forecast.yaml of the checkout
      cpu_kernels: false               # true: pure-PyTorch Mamba / NATTEN where the real ones are missing
      preprocess_cache_dir: data/polaris_cache
  adapter:
    class_path: backbones.polaris.PolarisAdapter
  hooks:                               # the scene tokens after the encoder's last LayerNorm (row 0 = focal)
    focal_embedding: net.norm
    scene_embedding: net.norm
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
