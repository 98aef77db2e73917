# A short schedule for smoke runs on a few hundred generated scenarios (not the paper's settings).
max_epochs: 60
early_stop_patience: 15
plateau_patience: 8
batch_size: 64
torch_threads: 1
