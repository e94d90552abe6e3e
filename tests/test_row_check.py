"""The row-offset (calibration fits the images) check must not report a misfit on dark frames."""

import numpy as np

from strobostereo.core import FramePair
from strobostereo.stereo import StereoReconstructor
from strobostereo.twin import load_rig


def test_dark_frames_make_the_row_check_unknown_not_a_misfit():
    rig = load_rig("default").scaled(0.25)
    cal = rig.calibration()
    w, h = cal.image_size
    rng = np.random.default_rng(0)
    # a filtered UV frame of a part that does not fluoresce: read noise around a few DN only
    left = rng.poisson(4.0, (h, w)).astype(np.uint16)
    right = rng.poisson(4.0, (h, w)).astype(np.uint16)
    rec = StereoReconstructor(cal, "fast")(FramePair(left, right))
    assert rec.meta["calibration_fits_images"] is None
    assert np.isnan(rec.meta["row_offset_px"])
    assert rec.meta["row_check_response"] < 0.1
