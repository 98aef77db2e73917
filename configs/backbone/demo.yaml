# DeMo from your checkout of fudan-zvg/DeMo (docs/backbones.md, "DeMo"):
#   export TRACS_DEMO_ROOT=/path/to/DeMo
#   tracs test    --config configs/backbone/demo.yaml --model.checkpoint_path /path/to/DeMo.ckpt
#   tracs predict --config configs/backbone/demo.yaml --config configs/predict.yaml --model.checkpoint_path ...
# The checkpoint is the upstream's own Lightning checkpoint (keys net.*), loaded unchanged.
# mamba_ssm (GPU) must be installed; on a CPU machine add --model.backbone.init_args.cpu_kernels true.
# configs/backbone/{qcnet,polaris}.yaml differ from this file only in the `model` section.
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
    class_path: backbones.demo.DeMoForecaster
    init_args:
      upstream_root: null              # null: $TRACS_DEMO_ROOT
      model_config: null               # null: <root>/conf/model/model_forecast.yaml (their hyper-parameters)
      cpu_kernels: false               # true: pure-PyTorch Mamba (backbones.cpu_ops) where mamba_ssm is absent
      preprocess_cache_dir: data/demo_cache
  adapter:
    class_path: backbones.demo.DeMoAdapter
  hooks:                               # the scene tokens after net.norm, which every decoder head reads
    focal_embedding: net.norm          # row 0 (the focal agent), picked in DeMoAdapter.select
    scene_embedding: net.norm          # mean over the valid agent tokens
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
