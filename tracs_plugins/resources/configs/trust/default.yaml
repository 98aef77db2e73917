# Trust-head fit of the paper's appendix B (the defaults of tracs_plugins.trust.config.TrustConfig).
# Use: tracs trust fit ... --config configs/trust/default.yaml
seed: 0
val_fraction: 0.1          # 90/10 split of the val split: training fold / internal validation fold
grid_size: 1000            # w* grid over [0, 1]
lr: 1.0e-3                 # Adam
weight_decay: 1.0e-4
batch_size: 256
max_epochs: 500
plateau_factor: 0.5        # ReduceLROnPlateau on val loss
plateau_patience: 15
min_lr: 1.0e-6
early_stop_patience: 30    # EarlyStopping on val loss
early_stop_min_delta: 1.0e-5
embedding_dim: 32          # BN -> Linear(2D -> 32) -> ReLU -> Dropout(0.5)
embedding_dropout: 0.5
hidden: [128, 64]          # BN -> 128 -> 64 -> 1, dropouts 0.3 / 0.2
trunk_dropout: [0.3, 0.2]
thresholds: [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95]
select_by: overall         # theta minimises overall bMinADE1 on the internal fold ("balanced": class-balanced)
policy: binary             # the gate the checkpoint applies by default; both policies are reported
accelerator: cpu
wandb: false               # true: also log to W&B (offline unless WANDB_MODE=online)
wandb_project: tracs-trust
num_workers: 0
scoring_batch_size: 32     # scenes per TraCS scorer call
scoring_workers: 0         # processes computing TraCS scores in parallel (0: in-process)
torch_threads: 1           # intra-op threads during the fit: 1 is fastest for this tiny head (null: automatic)
agent_selection: null      # other agents' predictions the TraCS scores see (null: every valid one; {}: the
                           # authors' filter, or a mapping of AgentSelection's fields): set it as the callback's
