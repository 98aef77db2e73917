"""Settings of the Lightning tests (their AV2-layout fixtures live in tests/conftest.py)."""

from __future__ import annotations

import os

import torch

os.environ.setdefault("WANDB_MODE", "offline")
# The CI machine is shared: with two intra-op threads competing with other processes,
# torch's OpenMP spin-waits make a training step ~30x slower than with one thread.
torch.set_num_threads(1)
