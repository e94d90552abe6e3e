"""Robustness sweep of the minimax cylinder references (MZCY, MCCY, MICY): no hang, all certified?

    python benchmarks/form_sweep.py [--cases 1500] [--seed 12345]

Random exact cylinders (``form.tests.test_cylinder.make_cylinder``): 2–8 sections, 8–90 points
per section, half length 1–30 mm, 2–5 lobes of up to 10 µm, a random axis tilt, and 0.01–1 µm
noise. Every case is fitted with the three minimax references; it prints each fit that is not
certified or takes over a second, then the totals.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from strobostereo.form.cylinder import reference_cylinder  # noqa: E402
from strobostereo.form.tests.test_cylinder import make_cylinder  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=1500)
    ap.add_argument("--seed", type=int, default=12345)
    a = ap.parse_args(argv)
    rs = np.random.default_rng(a.seed)
    n_fit = n_cert = 0
    slowest = 0.0
    t0 = time.perf_counter()
    for case in range(a.cases):
        n_sec, n_pt, half = int(rs.integers(2, 9)), int(rs.integers(8, 91)), float(rs.uniform(1, 30))
        k, seed = int(rs.integers(2, 6)), int(rs.integers(0, 2**31 - 1))
        rng = np.random.default_rng(seed)
        xyz, *_ = make_cylinder(n_sec=n_sec, n_pt=n_pt, half=half, d=tuple(rng.standard_normal(3)),
                                A=float(rng.uniform(0, 0.01)), k=k)
        xyz = xyz + float(rng.uniform(1e-5, 1e-3)) * rng.standard_normal(xyz.shape)
        for ref in ("MZCY", "MCCY", "MICY"):
            t = time.perf_counter()
            cert = reference_cylinder(xyz, ref).certified
            dt = time.perf_counter() - t
            slowest = max(slowest, dt)
            n_fit += 1
            n_cert += bool(cert)
            if not cert or dt > 1.0:
                print(f"case {case} {ref}: sections {n_sec}, points {n_pt}, half {half:.3f} mm, lobes {k}, "
                      f"seed {seed}: certified={cert}, {dt:.2f} s", flush=True)
    print(f"{a.cases} cases, {n_fit} fits: {n_cert} certified ({n_fit - n_cert} not), slowest fit {slowest:.2f} s, "
          f"total {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
