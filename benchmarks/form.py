"""Benchmark: minimax form references (MZ/MC/MI) on 3600-point profiles and a 16×360 cylinder.

Peers, measured side by side in this run:
* Time ratio < 1 means we are faster. Objectives are compared, not just RONt.
* MCCI: ``trimesh.nsphere.minimum_nsphere`` (MIT, furthest-site Voronoi vertices),
  ``miniball.get_bounding_ball`` (MIT, Welzl; optional, benchmark only: ``pip install miniball``)
  and ``cv2.minEnclosingCircle`` (Apache-2.0; float32 internally).
* MZCI, MICI, MZCY, MCCY, MICY: no open implementation exists; the peer is the brute-force
  formulation a user would write with scipy: Nelder–Mead on the exact non-linear objective,
  started from the LS fit (xatol 1e-12 mm, fatol 1e-15 mm).
* MZCI: also a single limaçon LP (scipy linprog, one linearisation about the LS centre), the
  textbook approximation (Chetwynd 1985).

Run: ``python benchmarks/form.py`` (prints a table; best of ``--repeat`` runs).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import linprog, minimize

from strobostereo.form import fit_lsci, reference_circle, reference_cylinder
from strobostereo.form.cylinder import _dist_jac as _cyl_dist_jac, _fit_ls_frame, _frame


def profile(n=3600, seed=0):
    rng = np.random.default_rng(seed)
    th = 2 * np.pi * np.arange(n) / n
    r = (25.0 + 0.003 * np.cos(2 * th + 0.4) + 0.0015 * np.cos(5 * th + 1.1) + 0.0008 * np.sin(7 * th)
         + 0.0002 * np.sin(23 * th + 0.5) + 0.0003 * rng.standard_normal(n))
    return np.c_[0.02 + r * np.cos(th), 0.01 + r * np.sin(th)]


def cylinder(n_sec=16, n_pt=360, seed=1):
    rng = np.random.default_rng(seed)
    d = np.array([0.0008, 0.0003, 1.0])
    d /= np.linalg.norm(d)
    u = np.array([1.0, 0, 0]) - d[0] * d
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    t = 2 * np.pi * np.arange(n_pt) / n_pt
    pts = []
    for s in np.linspace(-15, 15, n_sec):
        r = 12.0 + 0.0025 * np.cos(3 * t) + 0.001 * np.cos(2 * t + s / 10) + 2e-5 * s + 0.0002 * rng.standard_normal(n_pt)
        pts.append(np.array([0.03, -0.02, 0.0]) + s * d + 1e-6 * s**2 * u + r[:, None] * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v))
    return np.vstack(pts)


def best(fn, repeat):
    ts, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), out


def objective_um(d, kind):
    """The minimised quantity, µm: zone width (MZ), outer radius (MC), minus inner radius (MI)."""
    k = kind[:2]
    return 1e3 * {"MZ": d.max() - d.min(), "MC": d.max(), "MI": -d.min()}[k]


def ours_um(rc, kind):
    k = kind[:2]
    return 1e3 * {"MZ": rc.outer_radius_mm - rc.inner_radius_mm, "MC": rc.outer_radius_mm, "MI": -rc.inner_radius_mm}[k]


def nm_circle(xy, kind):
    c0, _ = fit_lsci(xy)
    m = xy.mean(axis=0)
    q = xy - m

    def f(c):
        d = np.hypot(q[:, 0] - c[0], q[:, 1] - c[1])
        return {"MZCI": d.max() - d.min(), "MCCI": d.max(), "MICI": -d.min()}[kind]

    res = minimize(f, c0 - m, method="Nelder-Mead", options={"xatol": 1e-12, "fatol": 1e-15, "maxiter": 20000, "maxfev": 40000})
    return objective_um(np.hypot(*(q - res.x).T), kind)


def limacon_lp(xy):
    c0, _ = fit_lsci(xy)
    v = xy - c0
    d = np.hypot(*v.T)
    u = v / d[:, None]
    n = len(xy)
    # d_i − u_i·δ ≤ Ro,  d_i − u_i·δ ≥ Ri ; min Ro − Ri (one linearisation, no iteration)
    A = np.block([[-u, -np.ones((n, 1)), np.zeros((n, 1))], [u, np.zeros((n, 1)), np.ones((n, 1))]])
    b = np.r_[-d, d]
    res = linprog([0, 0, 1, -1], A_ub=A, b_ub=b, bounds=[(None, None)] * 4, method="highs")
    c = c0 + res.x[:2]
    return objective_um(np.hypot(*(xy - c).T), "MZCI")


def nm_cylinder(xyz, kind):
    o, Q, p, _ = _frame(xyz, "bench")
    a0, _, _ = _fit_ls_frame(p)
    fun = _cyl_dist_jac(p)

    def f(a):
        d = fun(a)[0]
        return {"MZCY": d.max() - d.min(), "MCCY": d.max(), "MICY": -d.min()}[kind]

    res = minimize(f, a0, method="Nelder-Mead", options={"xatol": 1e-12, "fatol": 1e-15, "maxiter": 40000, "maxfev": 80000})
    return objective_um(fun(res.x)[0], kind)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    import cv2
    import trimesh.nsphere

    rows = []
    xy = profile()
    for kind in ("MZCI", "MCCI", "MICI"):
        t_us, rc = best(lambda: reference_circle(xy, kind), args.repeat)
        t_nm, v_nm = best(lambda: nm_circle(xy, kind), max(1, args.repeat // 2))
        rows.append((f"{kind} 3600 pts", "Nelder-Mead (scipy)", t_us, ours_um(rc, kind), t_nm, v_nm, rc.certified))
        if kind == "MZCI":
            t_lp, v_lp = best(lambda: limacon_lp(xy), args.repeat)
            rows.append((f"{kind} 3600 pts", "one limaçon LP (scipy)", t_us, ours_um(rc, kind), t_lp, v_lp, rc.certified))
        if kind == "MCCI":
            t_tm, (c_tm, r_tm) = best(lambda: trimesh.nsphere.minimum_nsphere(xy), args.repeat)
            d = np.hypot(*(xy - c_tm).T)
            rows.append((f"{kind} 3600 pts", "trimesh minimum_nsphere", t_us, ours_um(rc, kind), t_tm, objective_um(d, kind), rc.certified))
            try:  # MIT, pure Python Welzl algorithm; optional: pip install miniball
                import miniball

                m = xy.mean(axis=0)
                t_mb, (c_mb, _) = best(lambda: miniball.get_bounding_ball(xy - m, epsilon=1e-12), max(1, args.repeat // 2))
                d = np.hypot(*(xy - m - c_mb).T)
                rows.append((f"{kind} 3600 pts", "miniball 1.2 (Welzl)", t_us, ours_um(rc, kind), t_mb, objective_um(d, kind), rc.certified))
            except ImportError:
                print("(miniball not installed: that MCCI peer is skipped; pip install miniball)")
            f32 = xy.astype(np.float32)
            t_cv, (c_cv, r_cv) = best(lambda: cv2.minEnclosingCircle(f32), args.repeat)
            d = np.hypot(*(xy - np.array(c_cv)).T)
            rows.append((f"{kind} 3600 pts", "cv2.minEnclosingCircle", t_us, ours_um(rc, kind), t_cv, objective_um(d, kind), rc.certified))
    xyz = cylinder()
    for kind in ("MZCY", "MCCY", "MICY"):
        t_us, rcy = best(lambda: reference_cylinder(xyz, kind), max(1, args.repeat // 2))
        t_nm, v_nm = best(lambda: nm_cylinder(xyz, kind), 1)
        rows.append((f"{kind} 16×360", "Nelder-Mead (scipy)", t_us, ours_um(rcy, kind), t_nm, v_nm, rcy.certified))

    print("objective (minimised, µm): MZ zone width; MC outer radius; MI minus inner radius. "
          "peer − ours > 0: the peer's reference is worse (not optimal).\n")
    hdr = ("case", "peer", "ours s", "peer s", "time ratio ours/peer", "ours objective µm", "peer objective µm", "peer − ours µm", "certified")
    print(" | ".join(hdr))
    print(" | ".join("---" for _ in hdr))
    for case, peer, tu, vu, tp, vp, cert in rows:
        print(f"{case} | {peer} | {tu:.4f} | {tp:.4f} | {tu / tp:.3g} | {vu:.6f} | {vp:.6f} | {vp - vu:+.2e} | {cert}")


if __name__ == "__main__":
    main()
