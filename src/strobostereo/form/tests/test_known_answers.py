"""Known-answer sets in ../shared/data/metrology (reached only through the shared_data fixture)."""

import numpy as np
import pytest

from strobostereo.form import cylindricity, fit_lsci, reference_cylinder, roundness
from strobostereo.io.pointsets import read_points

pytestmark = pytest.mark.shared_data


def test_gander_1994_geometric_circle(shared_data):
    xy = read_points(shared_data("metrology/gander1994_circle") / "points.csv")
    c, r = fit_lsci(xy)
    # reproduced to 15 digits in the data README (Gauss–Newton in 40-digit arithmetic)
    assert c[0] == pytest.approx(4.73978241090607, abs=1e-9)
    assert c[1] == pytest.approx(2.98353269929248, abs=1e-9)
    assert r == pytest.approx(4.71422603779211, abs=1e-9)
    d = np.hypot(*(xy - c).T)
    assert ((d - r) ** 2).sum() == pytest.approx(1.22759907818366, abs=1e-9)


def test_roundness_3lobe_exact(shared_data):
    xy = read_points(shared_data("metrology/roundness") / "roundness_3lobe_exact.csv")
    res = roundness(xy)
    for ref, rad in (("LSCI", 20.0), ("MZCI", 20.0), ("MCCI", 20.004), ("MICI", 19.996)):
        rc = res[ref]
        np.testing.assert_allclose(rc.centre_mm, [0.012, -0.008], atol=1e-9)
        assert rc.radius_mm == pytest.approx(rad, abs=1e-9)
        tol = 1e-6 if ref == "LSCI" else 1e-3
        assert rc.RONt_um == pytest.approx(8.0, abs=tol), ref
    ls = res["LSCI"]
    assert ls.RONp_um == pytest.approx(4.0, abs=1e-6) and ls.RONv_um == pytest.approx(4.0, abs=1e-6)
    assert ls.RONq_um == pytest.approx(2.8284271247, abs=1e-6)
    assert res["MZCI"].outer_radius_mm == pytest.approx(20.004, abs=1e-9)
    assert res["MZCI"].inner_radius_mm == pytest.approx(19.996, abs=1e-9)
    assert all(res[r].certified for r in ("MZCI", "MCCI", "MICI"))


def test_roundness_mixed_lobes(shared_data):
    xy = read_points(shared_data("metrology/roundness") / "roundness_mixed_lobes.csv")
    res = roundness(xy)
    ls = res["LSCI"]
    np.testing.assert_allclose(ls.centre_mm, [0.020, 0.010], atol=1e-9)
    assert ls.radius_mm == pytest.approx(15.0, abs=1e-9)
    assert ls.RONt_um == pytest.approx(8.970399572614, abs=1e-6)
    assert ls.RONp_um == pytest.approx(3.894889038136, abs=1e-6)
    assert ls.RONv_um == pytest.approx(5.075510534478, abs=1e-6)
    assert ls.RONq_um == pytest.approx(2.442334948364, abs=1e-6)
    mz = res["MZCI"]
    np.testing.assert_allclose(mz.centre_mm, [0.020718621064, 0.009793776867], atol=1e-6)
    assert mz.RONt_um == pytest.approx(8.022389749153, abs=1e-3)
    assert mz.outer_radius_mm == pytest.approx(15.003148296126, abs=1e-6)
    assert mz.inner_radius_mm == pytest.approx(14.995125906377, abs=1e-6)
    assert set(mz.contacts_outer) == {174, 347} and set(mz.contacts_inner) == {89, 245}
    mc = res["MCCI"]
    np.testing.assert_allclose(mc.centre_mm, [0.020698645728, 0.009674411182], atol=1e-6)
    assert mc.radius_mm == pytest.approx(15.003140908861, abs=1e-6)
    assert mc.RONt_um == pytest.approx(8.131624848460, abs=1e-3)
    assert set(mc.contacts_outer) == {160, 174, 347}
    mi = res["MICI"]
    np.testing.assert_allclose(mi.centre_mm, [0.023561146403, 0.009148385036], atol=1e-6)
    assert mi.radius_mm == pytest.approx(14.995721999871, abs=1e-6)
    assert mi.RONt_um == pytest.approx(10.320718703968, abs=1e-3)
    assert set(mi.contacts_inner) == {89, 246, 305}
    assert all(res[r].certified for r in ("MZCI", "MCCI", "MICI"))


def test_tilted_3lobe_cylinder(shared_data):
    xyz = read_points(shared_data("metrology/cylindricity") / "cylinder_3lobe_tilted.csv")
    d_true = np.array([0.0008, 0.0003, 1.0]) / np.linalg.norm([0.0008, 0.0003, 1.0])
    for ref, rad in (("LSCY", 12.0), ("MZCY", 12.0), ("MCCY", 12.0025), ("MICY", 11.9975)):
        rc = reference_cylinder(xyz, ref)
        assert rc.CYLt_um == pytest.approx(5.0, abs=1e-4), ref
        assert rc.radius_mm == pytest.approx(rad, abs=1e-9), ref
        D, P = rc.axis_direction, rc.axis_point_mm
        # axis at global z = 0 and its slopes
        A = P - P[2] / D[2] * D
        assert A[0] == pytest.approx(0.03, abs=1e-6) and A[1] == pytest.approx(-0.02, abs=1e-6), ref
        assert D[0] / D[2] == pytest.approx(0.0008, abs=1e-8) and D[1] / D[2] == pytest.approx(0.0003, abs=1e-8), ref
        assert abs(D @ d_true) == pytest.approx(1.0, abs=1e-14)
    ls = reference_cylinder(xyz, "LSCY")
    assert ls.CYLp_um == pytest.approx(2.5, abs=1e-4) and ls.CYLv_um == pytest.approx(2.5, abs=1e-4)
    assert ls.CYLq_um == pytest.approx(1.767766953, abs=1e-6)
    res = cylindricity(xyz, references=("LSCY",))
    assert len(res["sections"]) == 16
    for s in res["sections"]:
        assert s.RONt_LSCI_um == pytest.approx(5.0, abs=1e-4) and s.RONt_MZCI_um == pytest.approx(5.0, abs=1e-4)
        assert s.diameter_mm == pytest.approx(24.0, abs=1e-9)
    assert res["STRt_LSLI_um"] < 1e-4 and res["STRt_MZLI_um"] < 1e-4
    assert res["diameter_variation_um"] < 1e-4
