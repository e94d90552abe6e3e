"""stereo stage."""
