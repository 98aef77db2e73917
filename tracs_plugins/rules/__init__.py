"""The ``tracs rules ...`` commands and rule learning from trajectories.

These modules sit above the rule engine (:mod:`tracs_plugins.resin`): they read scenes,
prediction caches, run configs, the scorer and the audit, which the engine must not import.
Keeping them here leaves ``resin`` the lowest layer. Importing this package imports nothing.
"""
