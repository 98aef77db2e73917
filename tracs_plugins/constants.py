"""Argoverse 2 motion-forecasting conventions: the one place their numbers are written.

Every default that depends on the data's time axis reads these names; configs state
the values once (``data.num_history_steps`` and friends, linked to the backbone by
the LightningCLI), and the data module passes them on to every later stage.

>>> AV2_HISTORY_STEPS + AV2_FUTURE_STEPS, AV2_DT
(110, 0.1)
"""

from __future__ import annotations

__all__ = [
    "AV2_HISTORY_STEPS",
    "AV2_FUTURE_STEPS",
    "AV2_DT",
    "AV2_NUM_MODES",
    "AV2_TEST_SCENARIOS",
    "AV2_VAL_SCENARIOS",
]

#: Observed steps per scenario: 5 s at 10 Hz; the last one (index 49) is "now".
AV2_HISTORY_STEPS: int = 50
#: Predicted steps per scenario: 6 s at 10 Hz.
AV2_FUTURE_STEPS: int = 60
#: Seconds between two steps (10 Hz).
AV2_DT: float = 0.1
#: Candidate trajectories a submission holds per focal agent (the benchmark's K).
AV2_NUM_MODES: int = 6
#: Focal agents in the AV2 motion-forecasting test split (the paper's n).
AV2_TEST_SCENARIOS: int = 24_984
#: Scenarios in the AV2 motion-forecasting val split (what the trust head is fitted on).
AV2_VAL_SCENARIOS: int = 24_988
