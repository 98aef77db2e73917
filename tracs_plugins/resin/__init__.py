"""resin."""
