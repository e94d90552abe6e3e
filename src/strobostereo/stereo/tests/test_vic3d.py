import numpy as np
import pytest

from strobostereo.core.errors import InputError
from strobostereo.stereo.vic3d import cardan_rotation, read_vic3d_calibration


def test_cardan_rotation_is_rz_ry_rx():
    a, b, g = 12.0, -30.0, 75.0
    ra, rb, rg = np.radians([a, b, g])
    Rx = np.array([[1, 0, 0], [0, np.cos(ra), -np.sin(ra)], [0, np.sin(ra), np.cos(ra)]])
    Ry = np.array([[np.cos(rb), 0, np.sin(rb)], [0, 1, 0], [-np.sin(rb), 0, np.cos(rb)]])
    Rz = np.array([[np.cos(rg), -np.sin(rg), 0], [np.sin(rg), np.cos(rg), 0], [0, 0, 1]])
    np.testing.assert_allclose(cardan_rotation(a, b, g), Rz @ Ry @ Rx, atol=1e-12)


def test_read_dice_static_speckle_calibration(shared_data):
    cal = read_vic3d_calibration(shared_data("dice_static_speckle") / "cal.xml")
    assert cal.image_size == (1280, 800)
    assert abs(cal.left.fx - 2468.528613) < 1e-6 and abs(cal.left.camera_matrix[0, 1] + 0.1711976745) < 1e-9
    assert abs(cal.baseline_mm - 131.87) < 0.05  # |C0 − C1| from both world→camera poses
    # toed-in by ≈ 2 × 9.015° about the vertical axis
    ang = np.degrees(np.arccos((np.trace(cal.R) - 1) / 2))
    assert abs(ang - 18.03) < 0.05


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_vic3d_calibration(tmp_path / "nope.xml")
    (tmp_path / "bad.xml").write_text("<project><calibration></calibration></project>")
    with pytest.raises(InputError, match="cameras 0 and 1"):
        read_vic3d_calibration(tmp_path / "bad.xml")


@pytest.mark.slow
def test_dice_static_noise_floor(shared_data):
    """Two exposures of an unmoved specimen: the shape difference is the noise floor."""
    import cv2

    from strobostereo.core import FramePair
    from strobostereo.stereo import StereoReconstructor

    d = shared_data("dice_static_speckle")
    cal = read_vic3d_calibration(d / "cal.xml")
    rc = StereoReconstructor(cal, "precise", step=16, follow_row_offset=True)
    recs = [rc(FramePair(cv2.imread(str(d / f"img_{f}_0.tif"), 0), cv2.imread(str(d / f"img_{f}_1.tif"), 0)))
            for f in ("0000", "0001")]
    g0, g1 = recs[0].disparity.grid_disparity_px, recs[1].disparity.grid_disparity_px
    ok = np.isfinite(g0) & np.isfinite(g1)
    assert ok.sum() > 1500
    per_frame = np.std(g1[ok] - g0[ok]) / np.sqrt(2)
    assert per_frame < 0.01  # px
    sig = np.median(recs[0].disparity.grid_sigma_px[ok])
    assert 0.5 < per_frame / sig < 2.0  # the per-point σ estimate describes the real noise
    z0, z1 = recs[0].depth.depth_mm, recs[1].depth.depth_mm
    both = np.isfinite(z0) & np.isfinite(z1)
    assert 1e3 * np.sqrt(np.mean((z1 - z0)[both] ** 2)) < 10.0  # µm at ≈ 405 mm
