"""Stereo calibration: board detection, per-camera then joint solve, outlier views, rectification."""
