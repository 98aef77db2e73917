"""What a command does end to end, above the pieces it combines.

- :mod:`.run_outputs`: every file of one ``tracs test`` run (rows, ``result.json``, CSV, Table 1, plots).
- :mod:`.trust_runs`: a split's trust inputs from its prediction cache, and ``tracs trust evaluate``.

This is the top of the core's layers (docs/architecture.md): it may import the pipeline, the
trust gate and the reports; nothing below imports it.
"""
