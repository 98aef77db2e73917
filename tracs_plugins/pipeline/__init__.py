"""The scene-level TraCS pipeline, without Lightning.

What runs per batch of forecasts, shared by ``TraCSCallback``, the trust head's fit
and the benchmarks:

- :mod:`.features` / :mod:`.dataset`: agent-centric tensors of AV2 scenario folders and
  their batch collate (the data module serves these);
- :mod:`.forecast_io`: a Forecast as NumPy arrays, for worker processes;
- :mod:`.scoring_pool`: scenes -> StaR Map -> rules -> trajectory scores (eq. 3), inline
  or in worker processes;
- :mod:`.scoring_spec`: the one constructor of the pool's ``ScoringSpec`` (the callback's and
  the trust fit's) and the record a trust gate keeps of it; :mod:`.run_config`: those
  settings read from a LightningCLI run config;
- :mod:`.postprocess`: trust gate, fusion (eq. 4) and per-scenario metrics;
- :mod:`.results` / :mod:`.outputs`: per-scenario rows, their aggregation and every
  file of a run (tables and plots come from :mod:`tracs_plugins.reports`).
"""

from __future__ import annotations

__all__: list[str] = []
