"""starmap."""
