"""ISO 21920-2 profile parameters on the analytic known-answer profiles (shared data)."""

import math

import numpy as np
import pytest

from strobostereo.core.errors import InputError
from strobostereo.core.maps import Profile
from strobostereo.io.profiles import read_profile_csv
from strobostereo.texture.profile import UNITS, canonical, mean_width, profile_parameters

# analytic_profiles/README.md, multisine_lc0p8.csv
IDEAL = dict(Ra=0.872435549, Rq=1.066652097, Rku=2.398624376, Rp=1.992616711, Rv=1.992871647,
             Rz=3.985488359, Rt=4.961333182)
IDEAL_W = dict(Wq=3.242433264, Wa=2.886936654, Wt=10.535045992)
TRUNC = dict(Ra=0.858727406, Rq=1.050197461, Rku=2.389486428, Rp=1.971183491, Rv=1.971394000,
             Rz=3.942577491, Rt=4.867881846)


@pytest.fixture(scope="module")
def multisine(shared_data):
    return read_profile_csv(shared_data("metrology/analytic_profiles") / "multisine_lc0p8.csv")


def test_multisine_truncated_kernel_policy_1e6(multisine):
    v = profile_parameters(multisine, 0, 0.8, end="truncated")
    for k, ref in TRUNC.items():
        assert v[k] == pytest.approx(ref, rel=1e-6), k
    assert abs(v["Rsk"]) < 1e-6


def test_multisine_ideal_policy(multisine):
    # Default policy: ±λc kernel with ISO 16610-28 renormalisation inside the λc/2 run-in.
    # Only ≤ 0.4 % of the kernel weight is missing at the window edge; measured deviation ≤ 1e-4.
    v = profile_parameters(multisine, 0, 0.8)
    for k, ref in {**IDEAL, **IDEAL_W}.items():
        assert v[k] == pytest.approx(ref, rel=2e-4), k


def test_multisine_ideal_gaussian_1e6_via_exact_transmission(multisine):
    # The evaluation window holds whole periods (50, 5, 2), so the closed-profile form of the
    # ISO 16610-21 filter (exact transmission) reproduces the ideal column to 1e-6.
    win = Profile(multisine.z_um[800:8800], multisine.dx_mm)
    v = profile_parameters(win, 0, 0.8, end="periodic")
    for k, ref in IDEAL.items():
        assert v[k] == pytest.approx(ref, rel=1e-6), k
    assert v["Rq"] == pytest.approx(math.sqrt((1.0**2 + 1.0**2 + 0.5248746453601375**2) / 2), rel=1e-9)


def test_sine_primary_profile(shared_data):
    p = read_profile_csv(shared_data("metrology/analytic_profiles") / "sine_single_P.csv")
    v = profile_parameters(p, 0, None, n_sections=None)
    assert v["Pa"] == pytest.approx(0.636567411628716, rel=1e-12)
    assert v["Pq"] == pytest.approx(0.707106781186548, rel=1e-12)
    assert abs(v["Psk"]) < 1e-9 and v["Pku"] == pytest.approx(1.5, rel=1e-9)
    assert v["Pp"] == pytest.approx(1.0) and v["Pv"] == pytest.approx(1.0)
    assert v["Pz"] == pytest.approx(2.0) and v["Pt"] == pytest.approx(2.0)
    assert v["PSm"] == pytest.approx(0.1, rel=1e-9)
    assert v["Pdq"] == pytest.approx(0.0444288293815837, rel=1e-3)
    # sections of 0.8 mm (Pz over 5 sections): with λc given, P keeps its full length for periodic
    v5 = profile_parameters(p, 0, 0.8, families=("P",), end="periodic", per_section=True)
    assert v5["Pz"] == pytest.approx(2.0) and len(v5["sections"]["Pz"]) == 5


def test_per_section_values_average_to_rz(multisine):
    v = profile_parameters(multisine, 0, 0.8, per_section=True)
    s = v["sections"]
    assert len(s["Rz"]) == 5
    assert np.mean(s["Rz"]) == pytest.approx(v["Rz"], rel=1e-12)
    assert np.mean(s["Rp"]) == pytest.approx(v["Rp"], rel=1e-12)
    assert max(s["Rz"]) == pytest.approx(v["Rzmax"], rel=1e-12)


def test_aliases_and_units():
    assert canonical("AA") == "Ra" and canonical("RMS") == "Rq" and canonical("Rmax") == "Rzmax"
    assert UNITS["Ra"] == "um" and UNITS["RSm"] == "mm" and UNITS["Mr1"] == "%" and UNITS["Wdq"] == "rad"
    x = np.arange(20000) * 0.0005
    z = np.sin(2 * np.pi * x / 0.1)
    v = profile_parameters(z, 0.0005, 0.8, names=["AA", "RMS", "Ra"])
    assert v["AA"] == v["Ra"] and v["RMS"] > v["Ra"]
    with pytest.raises(InputError):
        canonical("Rfoo")


def test_rsm_height_discrimination():
    x = np.arange(10000) * 0.001
    z = np.sin(2 * np.pi * x / 0.2) + 0.02 * np.sin(2 * np.pi * x / 0.01)  # ripple below 10 % Rz
    assert mean_width(z, 0.001, 0.1 * 2.0) == pytest.approx(0.2, rel=1e-3)


def test_material_ratio_family_on_known_distribution():
    # Uniform height distribution in [-1, 1]: curve is a straight line, Rk = 2, Rpk = Rvk = 0.
    rng = np.random.default_rng(1)
    z = rng.permutation(np.linspace(-1, 1, 40001))
    v = profile_parameters(z, 0.0001, 0.8, families=("R",))
    # the roughness of a random sequence is itself nearly uniform; check the P family instead
    vp = profile_parameters(z, 0.0001, None)
    assert vp["Pk"] == pytest.approx(2.0, rel=1e-3)
    assert vp["Ppk"] < 1e-3 and vp["Pvk"] < 1e-3
    assert vp["Pmr"] == pytest.approx(50.0, abs=0.01)  # c = 0 (mean line)
    assert vp["Pdc"] == pytest.approx(1.0 - 0.05 - 0.0, abs=1e-3)  # C(2.5 %) − C(50 %) = 0.95
    assert np.isfinite(v["Rk"])


def test_short_profile_and_nan_rejected():
    with pytest.raises(InputError, match="shorter than the cutoff allows"):
        profile_parameters(np.zeros(1000), 0.001, 0.8)
    z = np.zeros(5000)
    z[3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        profile_parameters(z, 0.001, 0.8)


def test_robust_option_runs_on_grooved_profile():
    dx = 0.001
    z = np.zeros(4000)
    for c in range(50, 4000, 120):
        z[c : c + 8] = -5.0
    plain = profile_parameters(z, dx, 0.8, families=("R",))
    rob = profile_parameters(z, dx, 0.8, families=("R",), robust=True)
    # grooves relative to the plateau: robust Rp is ~0 (plateau), plain Rp is lifted by the dip of the mean line
    assert rob["Rp"] < 0.2 < plain["Rp"]
