"""Backbone adapters (plain nn.Modules; configs choose them by class path)."""
