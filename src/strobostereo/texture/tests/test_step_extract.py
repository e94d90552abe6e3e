"""ISO 5436-1 groove/step evaluation and profile extraction along lines and arcs."""

import numpy as np
import pytest

from strobostereo.core.errors import InputError
from strobostereo.core.maps import HeightMap, Profile
from strobostereo.io.profiles import read_profile_csv
from strobostereo.texture.extract import extract_arc, extract_line
from strobostereo.texture.step import groove_depth, step_height


def test_a1_groove_known_answer(shared_data):
    p = read_profile_csv(shared_data("metrology/analytic_profiles") / "groove_A1_tilted.csv")
    g = groove_depth(p)  # groove found automatically
    assert g["depth_um"] == pytest.approx(2.0, abs=1e-9)
    assert g["slope_um_per_mm"] == pytest.approx(0.5, abs=1e-9)
    assert g["centre_mm"] == pytest.approx(0.6, abs=p.dx_mm)
    assert g["width_mm"] == pytest.approx(0.2, abs=1.01 * p.dx_mm)  # half-depth edges: ±1 sample
    g2 = groove_depth(p, centre_mm=0.6, width_mm=0.2)
    assert g2["depth_um"] == pytest.approx(2.0, abs=1e-12)


def test_a2_rounded_groove():
    dx = 0.0005
    x = np.arange(2401) * dx
    c, W, d = 0.6, 0.2, 1.5
    u = (x - c) / (W / 2)
    z = 0.3 * x + np.where(np.abs(u) < 1, -d * (1 - u**2), 0.0)  # parabolic bottom, depth d
    g = groove_depth(Profile(z, dx), centre_mm=c, width_mm=W, kind="A2")
    assert g["depth_um"] == pytest.approx(d, abs=1e-9)


def test_step_height_w3_regions():
    dx = 0.001
    x = np.arange(1001) * dx
    z = 0.2 * x + np.where(x > 0.5, 3.25, 0.0) + 0.01 * np.sin(2 * np.pi * x / 0.01)
    s = step_height(Profile(z, dx), edge_mm=0.5, region_mm=0.3)
    assert s["height_um"] == pytest.approx(3.25, abs=2e-3)
    s2 = step_height(Profile(z, dx))  # edge found automatically
    assert s2["edge_mm"] == pytest.approx(0.5, abs=4 * dx)
    with pytest.raises(InputError, match="region"):
        step_height(Profile(z, dx), edge_mm=0.5, region_mm=0.0001)


def test_no_groove_is_an_error():
    with pytest.raises(InputError):
        groove_depth(Profile(np.zeros(100), 0.001), centre_mm=0.05, width_mm=0.2)


def _plane_map(h=120, w=150, dx=0.01, dy=0.02):
    y, x = np.mgrid[0:h, 0:w]
    z = 1.0 + 0.5 * (x * dx) - 0.25 * (y * dy)
    return HeightMap(z, dx, dy), lambda xm, ym: 1.0 + 0.5 * xm - 0.25 * ym


def test_extract_line_resamples_exactly_on_a_plane():
    hm, f = _plane_map()
    p = extract_line(hm, (0.1, 0.2), (1.2, 1.9), spacing_mm=0.005)
    t = p.x_mm / np.hypot(1.1, 1.7)
    np.testing.assert_allclose(p.z_um, f(0.1 + 1.1 * t, 0.2 + 1.7 * t), atol=1e-9)
    assert p.dx_mm == 0.005


def test_extract_arc_on_radial_surface():
    dx = 0.01
    y, x = np.mgrid[0:201, 0:201] * dx
    r = np.hypot(x - 1.0, y - 1.0)
    hm = HeightMap(r**2, dx, dx)  # smooth: cubic spline reproduces it to ~1e-6
    p = extract_arc(hm, (1.0, 1.0), 0.6, 0.0, 270.0, spacing_mm=0.01)
    np.testing.assert_allclose(p.z_um, 0.36, atol=1e-6)
    assert p.length_mm == pytest.approx(0.6 * np.radians(270), abs=0.011)


def test_extract_missing_and_outside():
    hm, _ = _plane_map()
    z = hm.height_um.copy()
    z[60, :] = np.nan
    hn = HeightMap(z, hm.dx_mm, hm.dy_mm)
    with pytest.raises(InputError, match="missing"):
        extract_line(hn, (0.5, 0.0), (0.5, 2.0))
    p = extract_line(hn, (0.5, 0.0), (0.5, 2.0), allow_missing=True)
    assert np.isnan(p.z_um).any() and np.isfinite(p.z_um).any()
    with pytest.raises(InputError, match="leaves the height map"):
        extract_line(hm, (0.0, 0.0), (5.0, 0.0))
    with pytest.raises(InputError, match="no valid"):
        extract_line(HeightMap(np.full((5, 5), np.nan), 0.1, 0.1), (0, 0), (0.3, 0))


def test_mean_profile_groove_on_a_map():
    from strobostereo.texture.extract import mean_profile

    dx = 0.001
    x = np.arange(1201) * dx
    prof = 0.1 + 0.5 * x - 2.0 * ((x > 0.5) & (x < 0.7))
    z = np.tile(prof, (40, 1)) + np.linspace(-0.01, 0.01, 40)[:, None]  # rows differ by a constant
    z[3, 100:300] = np.nan
    p = mean_profile(HeightMap(z, dx, 0.002))
    g = groove_depth(p)
    assert g["depth_um"] == pytest.approx(2.0, abs=1e-9)
    with pytest.raises(InputError, match="valid points"):
        z2 = z.copy()
        z2[:30, 10] = np.nan
        mean_profile(HeightMap(z2, dx, 0.002))


def test_extract_marks_samples_whose_spline_support_touches_a_hole():
    dx = 0.01
    z = np.ones((20, 40))
    z[10, 20] = np.nan
    hm = HeightMap(z, dx, dx)
    # along the row through the hole, sub-pixel positions on both sides of it
    xs = np.arange(150, 251) * 0.001  # columns 15.0 … 25.0
    p = extract_line(hm, (xs[0], 0.1), (xs[-1], 0.1), spacing_mm=0.001, allow_missing=True)
    cols = xs / dx
    missing = np.isnan(p.z_um)
    # cubic support is floor(c)−1 … floor(c)+2: every sample with column 20 in that range is missing
    need = (np.floor(cols) - 1 <= 20) & (20 <= np.floor(cols) + 2)
    assert np.all(missing[need])
    np.testing.assert_allclose(p.z_um[~missing], 1.0, atol=1e-12)
