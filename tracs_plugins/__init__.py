"""TraCS plugins: make any motion-forecasting backbone rule-aware.

The library is organised by role (see ``docs/architecture.md``):

- :mod:`tracs_plugins.resin`: the Resin rule language (parse, check, compile, evaluate).
- :mod:`tracs_plugins.starmap`: Transitional StaR Maps (spatial relations with uncertainty).
- :mod:`tracs_plugins.scoring` / :mod:`tracs_plugins.metrics`: trajectory scores, fusion, AV2 metrics.
- :mod:`tracs_plugins.trust`: the trust gate.
- :mod:`tracs_plugins.lightning`: PyTorch Lightning integration.
- :mod:`tracs_plugins.sim`: Eclipse SUMO -> AV2-format scenario generator.

Importing the package has no side effects; heavy submodules load on first use.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
