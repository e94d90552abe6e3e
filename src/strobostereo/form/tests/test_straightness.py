"""ISO 12780-1 straightness of a 2-D profile line."""

import numpy as np
import pytest

from strobostereo.core.errors import InputError
from strobostereo.form import min_zone_width, reference_line, straightness


@pytest.mark.parametrize("slope", [0.0, 0.01, -0.3])
def test_sine_on_a_tilted_line_mz_is_analytic(slope):
    # 3 full periods with the extremes sampled: 3 peaks and 3 valleys alternate, so the minimum
    # zone is bounded by lines parallel to the baseline, 2A apart vertically
    A = 0.001
    x = np.arange(61) / 6.0
    z = 0.5 + slope * x + A * np.sin(2 * np.pi * x * 3 / 10)
    res = straightness(np.c_[x, z])
    mz, ls = res["MZLI"], res["LSLI"]
    assert mz.STRt_um == pytest.approx(2e3 * A / np.sqrt(1 + slope**2), rel=1e-9)
    assert mz.STRp_um == pytest.approx(mz.STRt_um / 2, rel=1e-9)
    assert abs(mz.direction[1] / mz.direction[0] - slope) < 1e-9
    assert mz.STRt_um <= ls.STRt_um + 1e-12
    # LS: residuals orthogonal to the line sum to zero
    assert abs(ls.deviations_um.mean()) < 1e-9


def test_straight_points_have_zero_straightness():
    x = np.linspace(-5, 5, 11)
    res = straightness(np.c_[x, 2 * x + 1])
    assert res["LSLI"].STRt_um < 1e-9 and res["MZLI"].STRt_um < 1e-9


def test_bad_line_input():
    with pytest.raises(InputError, match="at least 3"):
        reference_line([[0, 0], [1, 1]])
    with pytest.raises(InputError, match="NaN"):
        reference_line([[0, 0], [1, np.nan], [2, 2]])
    with pytest.raises(InputError, match="coincident"):
        reference_line([[1, 1], [1, 1], [1, 1]])
    with pytest.raises(InputError, match="reference"):
        reference_line([[0, 0], [1, 1], [2, 2.1]], "XXLI")


@pytest.mark.parametrize("seed", range(5))
def test_slp_mzli_equals_rotating_calipers_width(seed):
    # two independent exact methods: SLP + active-set polish, and the convex-hull minimum width
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 200))
    x = np.sort(rng.uniform(0, 30, n))
    z = 12.0 + rng.uniform(-0.01, 0.01) * x + 0.002 * rng.standard_normal(n) + 0.001 * np.sin(x)
    mz = reference_line(np.c_[x, z], "MZLI")
    assert mz.STRt_um == pytest.approx(1e3 * min_zone_width(np.c_[x, z]), abs=1e-9)
