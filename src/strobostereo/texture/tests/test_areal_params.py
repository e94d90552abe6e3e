"""ISO 25178-2 areal parameters: closed-form surfaces, NaN/mask handling, the real Alicona scans."""

import math

import numpy as np
import pytest

from strobostereo.core.errors import InputError
from strobostereo.core.maps import HeightMap
from strobostereo.io.x3p import read_x3p
from strobostereo.texture.areal import UNITS, areal_parameter, areal_parameters, prepare


def _sine_map(n=256, periods=8, along="x", amp=1.0, dx=0.001):
    i, j = np.mgrid[0:n, 0:n]
    t = j if along == "x" else i
    return HeightMap(amp * np.sin(2 * np.pi * periods * t / n), dx, dx)


def test_height_parameters_closed_form():
    n, per = 256, 8
    hm = _sine_map(n, per)
    v = areal_parameters(hm, level="mean")
    N = n // per  # samples per period
    assert v["Sq"] == pytest.approx(1 / math.sqrt(2), rel=1e-12)
    assert v["Sa"] == pytest.approx((2 / N) / math.tan(math.pi / N), rel=1e-12)  # grid value of 2A/π
    assert v["Sp"] == pytest.approx(1.0) and v["Sv"] == pytest.approx(1.0) and v["Sz"] == pytest.approx(2.0)
    assert abs(v["Ssk"]) < 1e-12 and v["Sku"] == pytest.approx(1.5, rel=1e-12)


def test_gradient_parameters_closed_form():
    n, per, dx = 256, 4, 0.001
    hm = _sine_map(n, per, amp=2.0, dx=dx)
    lam_um = n / per * dx * 1e3
    k = 2 * math.pi / lam_um
    h = dx * 1e3
    # forward differences of A sin(kx): rms = A·|2 sin(kh/2)/h|/√2 exactly on whole periods
    ref_sdq = 2.0 * 2 * math.sin(k * h / 2) / h / math.sqrt(2)
    v = areal_parameters(hm, names=["Sdq", "Sdr"], level="mean")
    # n−1 differences per row (the wrap-around one is missing), so compare with the discrete sum too
    zz = hm.height_um[0]
    exact = np.sqrt(np.mean((np.diff(zz) / h) ** 2))
    assert v["Sdq"] == pytest.approx(exact, rel=1e-12)
    assert v["Sdq"] == pytest.approx(ref_sdq, rel=3e-3)
    # Sdr ≈ mean(√(1+g²) − 1)·100 for small slopes, g = A k cos(kx): ≈ (A k)²/4·100
    assert v["Sdr"] == pytest.approx(100 * (2.0 * k) ** 2 / 4, rel=0.02)


def test_std_texture_direction():
    assert areal_parameter(_sine_map(along="x"), "Std", level="mean") == pytest.approx(0.0)
    assert areal_parameter(_sine_map(along="y"), "Std", level="mean") == pytest.approx(90.0)
    i, j = np.mgrid[0:256, 0:256]
    z = np.sin(2 * np.pi * 8 * (j - i) / 256)  # crests along the image diagonal; frequency vector at 45° (y up)
    assert areal_parameter(HeightMap(z, 0.001, 0.001), "Std", level="mean") == pytest.approx(45.0, abs=0.5)


def test_sal_str_product_of_sines():
    n, per, dx = 256, 8, 0.001
    i, j = np.mgrid[0:n, 0:n]
    z = np.sin(2 * np.pi * per * j / n) * np.sin(2 * np.pi * per * i / n)
    lam = n / per * dx
    v = areal_parameters(HeightMap(z, dx, dx), names=["Sal", "Str"], level="mean")
    # ACF = cos(2πτx/λ)cos(2πτy/λ)/4: 0.2 reached first along the axes, last along the diagonals
    sal = lam * math.acos(0.2) / (2 * math.pi)
    diag = math.sqrt(2) * lam * math.acos(math.sqrt(0.2)) / (2 * math.pi)
    assert v["Sal"] == pytest.approx(sal, rel=0.02)
    assert v["Str"] == pytest.approx(sal / diag, rel=0.03)


def test_str_nan_when_acf_does_not_decay():
    v = areal_parameters(_sine_map(along="x"), names=["Sal", "Str"], level="mean")
    assert np.isfinite(v["Sal"]) and np.isnan(v["Str"])


def test_material_family_uniform_distribution():
    rng = np.random.default_rng(3)
    z = rng.permutation(np.linspace(-2, 2, 300 * 300)).reshape(300, 300)
    v = areal_parameters(HeightMap(z, 0.001, 0.001), names=["Sk", "Spk", "Svk", "Smr1", "Smr2", "Smr", "Sdc"], level="mean")
    assert v["Sk"] == pytest.approx(4.0, rel=1e-3)
    assert v["Spk"] < 1e-2 and v["Svk"] < 1e-2
    assert v["Smr"] == pytest.approx(50.0, abs=0.01)
    assert v["Sdc"] == pytest.approx(4 * (0.5 - 0.025), rel=1e-3)


def test_nan_and_mask_are_excluded():
    rng = np.random.default_rng(5)
    z = rng.normal(size=(64, 80))
    zn = z.copy()
    zn[10:20, 5:9] = np.nan
    mask = np.ones_like(z, bool)
    mask[40:, :] = False
    hm = HeightMap(zn, 0.001, 0.001, mask=mask)
    v = areal_parameters(hm, names=["Sa", "Sq", "Sp"], level="mean")
    sel = zn[:40][np.isfinite(zn[:40])]
    d = sel - sel.mean()
    assert v["Sa"] == pytest.approx(np.mean(np.abs(d)), rel=1e-12)
    assert v["Sq"] == pytest.approx(np.sqrt(np.mean(d * d)), rel=1e-12)
    assert v["Sp"] == pytest.approx(d.max(), rel=1e-12)
    assert np.isfinite(areal_parameters(hm)["Sal"])


def test_plane_levelling_removes_tilt():
    i, j = np.mgrid[0:100, 0:120]
    base = np.sin(2 * np.pi * j / 20) * np.cos(2 * np.pi * i / 30)
    tilted = 3 + 0.02 * j - 0.05 * i + base
    tilted[5, 7] = np.nan
    a = prepare(HeightMap(tilted, 0.001, 0.001), level="plane")
    b0 = base.copy()
    b0[5, 7] = np.nan
    b = prepare(HeightMap(b0, 0.001, 0.001), level="plane")
    np.testing.assert_allclose(a, b, atol=1e-10)  # a plane added to the data is removed exactly
    assert np.nanmean(a) == pytest.approx(0.0, abs=1e-12)


def test_all_nan_map_is_an_error():
    with pytest.raises(InputError, match="no valid point"):
        areal_parameters(HeightMap(np.full((20, 20), np.nan), 0.001, 0.001))
    with pytest.raises(InputError, match="unknown areal parameter"):
        areal_parameters(HeightMap(np.zeros((4, 4)), 0.001, 0.001), names=["Sfoo"])
    assert set(UNITS) >= {"Sa", "Sal", "Str", "Std", "Sk", "Smr1"}


# Computed values of opengps_x3p_samples/README.md (valid points; numpy float64), not certified.
SCANS = {
    ("KautschukInfiniteFocus.x3p", "mean"): dict(Sa=2.705277, Sq=3.398872, Ssk=0.732665, Sku=3.686634, Sp=16.075202, Sv=9.609209, Sz=25.684411),
    ("KautschukInfiniteFocus.x3p", "plane"): dict(Sa=2.704509, Sq=3.398380, Ssk=0.736167, Sku=3.685635, Sp=16.040394, Sv=9.548323, Sz=25.588716),
    ("SkiInfiniteFocus.x3p", "mean"): dict(Sa=15.237410, Sq=18.154966, Ssk=-0.872994, Sku=2.543470, Sp=32.305763, Sv=51.930560, Sz=84.236322),
    ("SkiInfiniteFocus.x3p", "plane"): dict(Sa=15.237946, Sq=18.154954, Ssk=-0.873851, Sku=2.544348, Sp=32.273497, Sv=51.933617, Sz=84.207114),
}


@pytest.mark.parametrize("name,level", list(SCANS))
def test_real_scans_height_parameters(shared_data, name, level):
    hm = read_x3p(shared_data("metrology/opengps_x3p_samples") / name)
    v = areal_parameters(hm, names=list(SCANS[(name, level)]), level=level)
    for k, ref in SCANS[(name, level)].items():
        assert v[k] == pytest.approx(ref, abs=2e-6, rel=1e-6), k


def test_histogram_material_curve_matches_exact_sort():
    from strobostereo.texture.material import MaterialCurve

    rng = np.random.default_rng(11)
    v = np.concatenate([rng.normal(size=2_000_000), rng.exponential(2.0, 500_000) + 1.5])  # skewed, with peaks
    exact = MaterialCurve(v).core()
    hist = MaterialCurve(v, exact_limit=1000).core()  # force the O(n) histogram path
    for k in ("Rk", "Rpk", "Rvk", "Mr1", "Mr2"):
        assert hist[k] == pytest.approx(exact[k], rel=1e-5), k
    a, b = MaterialCurve(v), MaterialCurve(v, exact_limit=1000)
    assert b.ratio(0.3) == pytest.approx(a.ratio(0.3), abs=1e-12)
    assert b.section_height_difference(2.5, 50) == pytest.approx(a.section_height_difference(2.5, 50), rel=1e-5)


@pytest.mark.parametrize("name", list(UNITS))
def test_every_parameter_rejects_an_all_nan_map(name):
    hm = HeightMap(np.full((16, 16), np.nan), 0.001, 0.001)
    for level in ("mean", "plane"):
        with pytest.raises(InputError, match="valid point"):
            areal_parameter(hm, name, level=level)
