"""Curvature bias of the first-order subset shape function and its optional correction.

A first-order warp fitted to a disparity field d(x) = d₀ + ½c·x² returns d₀ + ½c⟨x²⟩ at the
subset centre (docs/stereo.md, "Curvature bias of precise mode"); ``curvature_correction=True``
in :func:`match_dic` subtracts that term. Checked on a synthetic quadratic field and on the twin's
gauge pin (LS cylinder radius vs truth, exact calibration).
"""

import numpy as np
import pytest
from scipy import ndimage

from strobostereo.stereo.dic import match_dic

H, W = 120, 240
X0 = W / 2


def _pair(c: float, d0: float = 20.0):
    """Speckle left image and a right image with the disparity field d(x) = d0 + ½c(x − X0)²."""
    rng = np.random.default_rng(0)
    left = ndimage.gaussian_filter(rng.standard_normal((H, W)), 1.2)
    left = (left - left.min()) / np.ptp(left) * 200 + 20

    def d_of(x):
        return d0 + 0.5 * c * (x - X0) ** 2

    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    xl = xx.copy()
    for _ in range(20):  # right x = left x − d(left x): fixed point for the left x of each right pixel
        xl = xx + d_of(np.clip(xl, -W, 2 * W))
    right = ndimage.map_coordinates(left, [yy, xl], order=3, mode="mirror")
    return left, right, d_of


def _grid_error(left, right, d_of, subset, cc):
    r = match_dic(left, right, 0.0, 40.0, subset=subset, step=4, curvature_correction=cc, dense=False)
    GX, GY = np.meshgrid(r.grid_x, r.grid_y)
    e = r.grid_disparity_px - d_of(GX)
    m = (np.abs(GX - X0) < 60) & (GY > 25) & (GY < H - 25)
    return np.nanmean(e[m]), np.nanstd(e[m])


def test_first_order_bias_matches_half_curvature_times_second_moment_and_is_removed():
    c = -6e-3  # px/px², about twice the gauge pin's apex curvature at scale 0.5
    left, right, d_of = _pair(c)
    M = 10  # 21 px subsets
    model = 0.5 * c * M * (M + 1) / 3  # ½c⟨x²⟩, ⟨x²⟩ of a uniform (2M+1) px subset
    bias, _ = _grid_error(left, right, d_of, 2 * M + 1, False)
    assert abs(bias - model) < 0.1 * abs(model)
    bias_c, _ = _grid_error(left, right, d_of, 2 * M + 1, True)
    assert abs(bias_c) < 0.1 * abs(model)


def test_correction_leaves_a_flat_field_alone():
    left, right, d_of = _pair(0.0)
    b0, s0 = _grid_error(left, right, d_of, 21, False)
    b1, s1 = _grid_error(left, right, d_of, 21, True)
    assert abs(b1) < 0.003
    assert s1 < 1.5 * s0 + 1e-4


def test_gauge_pin_radius_bias_drops_with_curvature_correction():
    from strobostereo.pipeline.demo import analyse_gauge_pin
    from strobostereo.stereo import StereoReconstructor
    from strobostereo.twin import load_rig, make_scene
    from strobostereo.twin.render import render_frame

    rig = load_rig("default").scaled(0.375)
    sc = make_scene("gauge-pin")
    fr = render_frame(rig, sc, 0.0, supersample=3)
    w2l = load_rig("default").calibration().meta["world_to_left"]
    err = {}
    for cc in (False, True):
        rec = StereoReconstructor(rig.calibration(), "precise", depth_range_mm=(120.0, 165.0), step=4, subset=21,
                                  curvature_correction=cc)(fr.pair)
        an = analyse_gauge_pin(rec.cloud, sc.truth, w2l)
        assert an["ok"], an
        err[cc] = an["radius_error_um"]
    # measured on this render: −63.5 µm without, −21 µm with (docs/stereo.md)
    assert err[False] < -40.0
    assert abs(err[True]) < 0.5 * abs(err[False])
    assert abs(err[True]) < 30.0


@pytest.mark.parametrize("bad", [4, 0])
def test_subset_checks_unchanged(bad):
    from strobostereo.core.errors import InputError

    left, right, _ = _pair(0.0)
    with pytest.raises(InputError):
        match_dic(left, right, 0.0, 40.0, subset=bad, curvature_correction=True)
