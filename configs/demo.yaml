# `tracs demo`: the whole TraCS pipeline on generated scenarios, sized for < 15 min on 2 CPU cores.
# Every section is optional; `tracs demo --config my_demo.yaml` overrides these values.
# Stages (each skipped when a re-run finds it finished): data -> fit -> predict -> trust -> test.

sim:                          # tracs_plugins.sim.SimConfig fields (root is <run>/data)
  num_scenarios: 2000
  seed: 0
  scenarios_per_episode: 100
  splits: {train: 0.6, val: 0.2, test: 0.2}   # whole episodes go to one split
  demand: {agents_per_minute: 150, duration_s: 120, warmup_s: 30}

backbone:                     # model.backbone of the LightningCLI configs
  class_path: backbones.reference.ReferenceForecaster
  init_args: {num_modes: 6, num_future_steps: 60, num_history_steps: 50, hidden_dim: 128}
hooks: {focal_embedding: focal_head_in, scene_embedding: scene_pool, mode_logits: mode_head}

fit:                          # a brief training of the reference backbone
  max_epochs: 8
  batch_size: 32
  learning_rate: 0.001
  weight_decay: 0.0001
  num_workers: 1

trust:                        # tracs_plugins.trust.TrustConfig: the paper's appendix-B schedule
  config: configs/trust/default.yaml
  torch_threads: 1            # tiny batches: one thread is faster on 2 shared cores
  scoring_workers: 2

test:
  batch_size: 32
  callback:                   # TraCSCallback arguments (trust_checkpoint comes from the trust stage)
    rules: configs/rules/all.resin
    scoring_workers: 2
    write_submission: true

tracking: {project: tracs-demo, wandb: true, tensorboard: false}
