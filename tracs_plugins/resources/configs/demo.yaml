# `tracs demo`: the whole TraCS pipeline on generated scenarios (time on 2 CPU cores: docs/benchmarks.md).
# Every key is optional; `tracs demo --config my_demo.yaml` overrides these values key by key, and every
# key is checked (name and type) before any stage starts.
# Stages (each skipped when a re-run finds it finished): data -> fit -> predict -> trust -> test.

seed: 0                       # the fit's initialisation, dropout and batch order (sim and trust: own seeds)

sim:                          # tracs_plugins.sim.SimConfig (root is <run>/data). Its `window` sets the
  num_scenarios: 2000         # time axis (50 observed + 60 future steps at 0.1 s) that every stage reads.
  seed: 0
  scenarios_per_episode: 100
  splits: {train: 0.6, val: 0.2, test: 0.2}   # whole episodes go to one split
  demand: {agents_per_minute: 150, duration_s: 120, warmup_s: 30}

backbone:                     # model.backbone of the LightningCLI configs (time axis added from the data)
  class_path: backbones.reference.ReferenceForecaster
  init_args: {num_modes: 6, hidden_dim: 128}
hooks: {focal_embedding: focal_head_in, scene_embedding: scene_pool, mode_logits: mode_head}

fit:                          # a brief training of the reference backbone
  max_epochs: 8
  batch_size: 32
  learning_rate: 0.001
  weight_decay: 0.0001
  num_workers: 1
  torch_threads: null         # null: the cores the loader workers leave (1 on 2 cores)

trust:                        # tracs_plugins.trust.TrustConfig: the paper's appendix-B schedule (its defaults)
  scoring_workers: 2

test:
  batch_size: 32
  torch_threads: null         # null: the cores the scoring workers leave
  callback:                   # TraCSCallback arguments (trust_checkpoint comes from the trust stage)
    rules: [all]              # the shipped conjunction of the paper's seven programs
    scoring_workers: 2
    write_submission: true
    metric_convention: av2    # av2 (official definitions) | paper (the authors' evaluation script)

compare:                      # re-score the cached test predictions with a second program (no refit)
  enabled: true
  rules: [pedestrians, cyclists, motorcyclists, buses, lanes, vehicles_guarded, safety_distances]
  label: guarded              # rule 6 guarded by is_vehicle, as in the authors' own program
  metric_convention: av2

tracking: {project: tracs-demo, wandb: true, tensorboard: false}
