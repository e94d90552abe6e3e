"""strobe stage."""
