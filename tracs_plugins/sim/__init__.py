"""Eclipse SUMO -> AV2-format motion-forecasting scenarios (issue #4).

>>> from tracs_plugins.sim import SimConfig
>>> SimConfig(num_scenarios=10).window.num_steps
110

``generate_dataset(SimConfig.from_yaml(config_path("sim/default.yaml"), root="data/sim"))`` (``config_path`` from :mod:`tracs_plugins.resources`)
writes ``<root>/<split>/<scenario_id>/{scenario_<id>.parquet, log_map_archive_<id>.json}``
and ``<root>/manifest.json``; every folder loads with :func:`tracs_plugins.scene.load_scene`.
"""

from tracs_plugins.sim.config import (
    VIOLATIONS,
    DemandConfig,
    NetworkConfig,
    SimConfig,
    ViolationConfig,
    WindowConfig,
)
from tracs_plugins.sim.dataset import generate_dataset
from tracs_plugins.sim.errors import (
    DemandError,
    NetworkError,
    SimConfigError,
    SimError,
    SumoNotFoundError,
    SumoRunError,
)

__all__ = [
    "SimConfig",
    "NetworkConfig",
    "DemandConfig",
    "ViolationConfig",
    "WindowConfig",
    "VIOLATIONS",
    "generate_dataset",
    "SimError",
    "SimConfigError",
    "SumoNotFoundError",
    "NetworkError",
    "DemandError",
    "SumoRunError",
]
