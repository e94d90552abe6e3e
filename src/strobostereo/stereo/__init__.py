"""Dense 3-D reconstruction: SGBM seeds (fast), subset stereo-DIC refinement (precise), PatchMatch
(quality), triangulation with the full calibrated model and propagated uncertainty, post-processing.

>>> from strobostereo.stereo import match, reconstruct
"""

from strobostereo.stereo.pipeline import (
    MODES,
    MatchResult,
    Reconstruction,
    StereoReconstructor,
    match,
    reconstruct,
)

__all__ = ["MODES", "MatchResult", "Reconstruction", "StereoReconstructor", "match", "reconstruct"]
