"""AV2 motion-forecasting metrics (minADE, minFDE, MR, brier variants) per class and balanced.

Three layers, as in torchmetrics: private ``_update``/``_compute`` helpers, public
functions (:func:`forecast_metrics`, :func:`class_summary`) and the accumulating
:class:`ForecastMetrics`. See ``docs/scoring.md`` for the conventions.
"""

from tracs_plugins.metrics.checks import OnUnnormalized, check_probabilities
from tracs_plugins.metrics.forecast import ForecastMetrics
from tracs_plugins.metrics.functional import (
    METRIC_CONVENTIONS,
    METRIC_NAMES,
    MISS_THRESHOLD_M,
    MetricConvention,
    best_mode,
    class_summary,
    forecast_metrics,
    metric_key,
)

__all__ = [
    "METRIC_CONVENTIONS",
    "METRIC_NAMES",
    "MISS_THRESHOLD_M",
    "ForecastMetrics",
    "MetricConvention",
    "OnUnnormalized",
    "best_mode",
    "check_probabilities",
    "class_summary",
    "forecast_metrics",
    "metric_key",
]
