"""Property tests: invariants every definition must satisfy (hypothesis)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from strobostereo.core.maps import HeightMap
from strobostereo.texture.areal import areal_parameters
from strobostereo.texture.profile import profile_parameters

_AREAL = ["Sa", "Sq", "Sp", "Sv", "Sz", "Ssk", "Sku", "Sdq", "Sk", "Spk", "Svk", "Smr1", "Smr2"]


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), shift=st.floats(-100, 100), scale=st.floats(0.1, 10))
def test_areal_shift_and_scale(seed, shift, scale):
    z = np.random.default_rng(seed).normal(size=(24, 30))
    a = areal_parameters(HeightMap(z, 0.001, 0.001), names=_AREAL, level="plane")
    b = areal_parameters(HeightMap(scale * z + shift, 0.001, 0.001), names=_AREAL, level="plane")
    for k in ("Sa", "Sq", "Sp", "Sv", "Sz", "Sk", "Spk", "Svk"):
        assert np.isclose(b[k], scale * a[k], rtol=1e-8, atol=1e-9), k
    for k in ("Ssk", "Sku", "Smr1", "Smr2"):
        assert np.isclose(b[k], a[k], rtol=1e-6, atol=1e-6), k
    assert a["Sa"] <= a["Sq"] + 1e-12 and np.isclose(a["Sz"], a["Sp"] + a["Sv"])


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), tilt=st.floats(-2, 2), offset=st.floats(-50, 50))
def test_roughness_ignores_offset_and_tilt(seed, tilt, offset):
    # The Gaussian mean line reproduces a straight line exactly where the kernel is complete;
    # inside the evaluation window only the ≤ 0.4 % tail is renormalised, so a tilt leaks a little.
    dx = 0.002
    n = 2000
    x = np.arange(n) * dx
    z = np.random.default_rng(seed).normal(size=n)
    a = profile_parameters(z, dx, 0.8, families=("R",))
    b = profile_parameters(z + offset + tilt * x, dx, 0.8, families=("R",))
    assert np.isclose(b["Rq"], a["Rq"], rtol=2e-3)
    assert np.isclose(b["Rz"], a["Rz"], rtol=5e-3)
    c = profile_parameters(z + offset, dx, 0.8, families=("R",))
    for k in ("Ra", "Rq", "Rz", "Rt", "Rsk", "Rku"):
        assert np.isclose(c[k], a[k], rtol=1e-9, atol=1e-9), k
