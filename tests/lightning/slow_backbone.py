"""A deliberately slow stand-in backbone for the interruption test (runs in a subprocess)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import torch

from backbones.constant_velocity import ConstantVelocityForecaster


class SlowForecaster(ConstantVelocityForecaster):
    """Constant velocity, ``delay`` seconds per call; appends the batch's ids to ``calls_file``."""

    def __init__(self, delay: float = 0.5, calls_file: str | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.delay = delay
        self.calls_file = calls_file

    def forward(self, batch: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        time.sleep(self.delay)
        if self.calls_file:
            with open(self.calls_file, "a", encoding="utf-8") as fh:
                fh.write("\n".join(batch["scenario_id"]) + "\n")
        return super().forward(batch)
