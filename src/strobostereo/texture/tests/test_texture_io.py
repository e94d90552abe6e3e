"""io/x3p.py and io/profiles.py: openGPS x3p samples (incl. the sample4 offset trap), CSV rules."""

import numpy as np
import pytest

from strobostereo.core.errors import InputError
from strobostereo.core.maps import HeightMap, Profile
from strobostereo.io.profiles import read_profile_csv, write_profile_csv
from strobostereo.io.x3p import read_x3p, write_x3p

# opengps_x3p_samples/README.md: the 4×4 matrix (m) shared by the small samples, NaN = missing
M = np.array([
    [0.486219120804151, 0.00346341436648013, -0.808368571682830, -0.579793099037002],
    [0.857622027393310, 1.04759602566142, 1.01879225277798, np.nan],
    [0.823683772970184, 0.797872489327661, -0.557459388341694, -0.233247858849220],
    [0.675397146760858, 0.420737549074718, 0.642069248110950, -0.215696638464903],
])


@pytest.fixture(scope="module")
def x3pdir(shared_data):
    return shared_data("metrology/opengps_x3p_samples")


@pytest.mark.parametrize("name", ["ISO5436-sample1.x3p", "ISO5436-sample1_bin.x3p"])
def test_sample1(x3pdir, name):
    h = read_x3p(x3pdir / name)
    np.testing.assert_allclose(h.height_um, M * 1e6, rtol=1e-12, equal_nan=True)
    assert h.dx_mm == pytest.approx(16.016) and h.dy_mm == pytest.approx(16.016)
    assert np.isnan(h.height_um[1, 3]) and np.count_nonzero(np.isnan(h.height_um)) == 1


@pytest.mark.parametrize("name", ["ISO5436-sample4.x3p", "ISO5436-sample4_bin.x3p"])
def test_sample4_integer_z_offset_applied(x3pdir, name):
    # z = 0.001·stored − 0.5 (m): the offset comes from the CZ axis description
    h = read_x3p(x3pdir / name)
    assert h.height_um[0, 0] == pytest.approx(0.486e6, abs=1e-6)  # stored 986; 0.986 m if the offset were ignored
    np.testing.assert_allclose(h.height_um, M * 1e6, atol=0.5e3 + 1e-6, equal_nan=True)  # to 3 decimals in m
    assert np.isnan(h.height_um[1, 3])
    assert h.meta["z_offset_m"] == pytest.approx(-0.5)


def test_sample3_mixed_axes(x3pdir):
    # CX incremental (offset 0.1 m), CY absolute int16 (increment 2, offset 1), CZ offset 2.0 m
    h = read_x3p(x3pdir / "ISO5436-sample3.x3p")
    np.testing.assert_allclose(h.height_um, (M + 2.0) * 1e6, rtol=1e-12, equal_nan=True)
    assert h.meta["x0_mm"] == pytest.approx(100.0)
    assert h.dy_mm == pytest.approx(2000.0)


def test_point_cloud_rejected(x3pdir):
    with pytest.raises(InputError, match="point_cloud"):
        read_x3p(x3pdir / "ISO5436-sample2.x3p")


def test_real_scan_header(x3pdir):
    h = read_x3p(x3pdir / "KautschukInfiniteFocus.x3p")
    assert h.shape == (634, 860)
    assert h.dx_mm == pytest.approx(2.279984215e-3) and h.dy_mm == pytest.approx(2.279794519e-3)
    assert np.count_nonzero(np.isnan(h.height_um)) == 5296
    assert np.nanmin(h.height_um) == pytest.approx(-9.590287, abs=1e-5)
    assert np.nanmax(h.height_um) == pytest.approx(16.094124, abs=1e-5)


def test_x3p_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    z = rng.normal(size=(7, 9))
    z[2, 3] = np.nan
    mask = np.ones_like(z, bool)
    mask[0, 0] = False
    p = write_x3p(tmp_path / "a.x3p", HeightMap(z, 0.002, 0.003, mask=mask))
    h = read_x3p(p)
    ref = z.copy()
    ref[0, 0] = np.nan
    np.testing.assert_allclose(h.height_um, ref, rtol=1e-12, atol=1e-12, equal_nan=True)
    assert h.dx_mm == pytest.approx(0.002) and h.dy_mm == pytest.approx(0.003)


def test_x3p_missing_and_corrupt(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_x3p(tmp_path / "nope.x3p")
    bad = tmp_path / "bad.x3p"
    bad.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a readable x3p"):
        read_x3p(bad)


def test_csv_profile_round_trip_and_comments(tmp_path):
    prof = Profile(np.sin(np.arange(50) * 0.1), 0.0005, x0_mm=1.0)
    p = write_profile_csv(tmp_path / "p.csv", prof, comment="made here\nsecond line")
    back = read_profile_csv(p)
    np.testing.assert_allclose(back.z_um, prof.z_um, rtol=1e-15)
    assert back.dx_mm == pytest.approx(0.0005, rel=1e-12) and back.x0_mm == pytest.approx(1.0)
    assert back.meta["comments"] == ["made here", "second line"]


def test_csv_non_uniform_sampling_rejected(tmp_path):
    p = tmp_path / "nu.csv"
    p.write_text("# comment\nx_mm,z_um\n0,0\n0.001,1\n0.002,0\n0.0035,1\n0.0045,0\n")
    with pytest.raises(InputError, match="non-uniform sampling"):
        read_profile_csv(p)


@pytest.mark.parametrize("text,msg", [
    ("x_mm,z_um\n0,0\n0.001,nan\n0.002,1\n", "non-finite"),
    ("x_mm,z_um\n0,0\n0.002,1\n0.001,2\n", "increase"),
    ("x_mm,z_um\n0,0\n", "at least 2"),
    ("x_mm,z_um\n0,0\n0.001,abc\n", "not a number"),
    ("height,foo\n0,0\n0.001,1\n", "header"),
])
def test_csv_bad_input(tmp_path, text, msg):
    p = tmp_path / "b.csv"
    p.write_text(text)
    with pytest.raises(InputError, match=msg):
        read_profile_csv(p)


def test_x3p_profile_feature(tmp_path):
    import x3pio

    from strobostereo.io.x3p import read_x3p_profile

    z = np.sin(np.arange(300) * 0.05)
    p = tmp_path / "prf.x3p"
    x3pio.write(p, z * 1e-6, x_scale=0.5e-6)
    prof = read_x3p_profile(p)
    np.testing.assert_allclose(prof.z_um, z, rtol=1e-12, atol=1e-12)
    assert prof.dx_mm == pytest.approx(0.0005)
    with pytest.raises(InputError, match="profile file, not an areal"):
        read_x3p(p)
