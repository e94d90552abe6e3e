"""Material ratio (Abbott–Firestone) curve and the Rk/Sk family, ISO 13565-2 / ISO 21920-2 §4.5 /
ISO 25178-2 §4.4; shared by profiles (Rmr, Rdc, Rk, Rpk, Rvk, Mr1, Mr2) and surfaces (Smr, Sdc,
Sk, Spk, Svk, Smr1, Smr2).
"""

from __future__ import annotations

import numpy as np

from strobostereo.core.errors import InputError

#: Step of the material-ratio grid (%) on which the 40 % secant of ISO 13565-2 §4.3 is searched.
MR_STEP_PCT = 0.01


class MaterialCurve:
    """Material ratio curve of a set of heights (µm): ``height(mr)`` and ``ratio(c)``.

    Heights are sorted once (descending); ``height(mr)`` interpolates linearly between the
    sorted values placed at ``mr_i = 100·i/(N−1)`` %, so ``height(0)`` is the highest peak and
    ``height(100)`` the deepest valley.
    """

    def __init__(self, heights_um):
        z = np.asarray(heights_um, dtype=float).ravel()
        z = z[np.isfinite(z)]
        if z.size < 2:
            raise InputError("heights", "need at least 2 valid points for a material ratio curve")
        self.z_desc = -np.sort(-z)  # one sort, reused by every parameter
        self.n = z.size

    def height(self, mr_pct):
        """Height (µm) at material ratio ``mr_pct`` (%), ISO 21920-2 inverse material ratio."""
        pos = np.asarray(mr_pct, dtype=float) / 100.0 * (self.n - 1)
        return np.interp(pos, np.arange(self.n), self.z_desc)

    def ratio(self, c_um):
        """Material ratio (%) at height ``c_um``: the share of points at or above ``c_um``."""
        # z_desc is descending; count points >= c (ISO 21920-2 Rmr(c), ISO 25178-2 Smr(c))
        k = np.searchsorted(-self.z_desc, -np.asarray(c_um, dtype=float), side="right")
        return 100.0 * k / self.n

    def core(self):
        """ISO 13565-2 §4.3–4.5: equivalent straight line over the least-steep 40 % region, core parameters.

        Returns dict with ``Rk``, ``Rpk``, ``Rvk``, ``Mr1`` (%), ``Mr2`` (%), and the core limits
        ``upper_um``, ``lower_um``.
        """
        mr = np.arange(0.0, 100.0 + MR_STEP_PCT / 2, MR_STEP_PCT)
        c = self.height(mr)
        w = int(round(40.0 / MR_STEP_PCT))
        slopes = (c[w:] - c[:-w]) / 40.0  # µm per % (negative: the curve falls)
        j = int(np.argmin(np.abs(slopes)))  # first of the least-steep secants locates the central region
        # ISO 13565-2 §4.3: the equivalent straight line is the least-squares line through the
        # curve over that central 40 % region.
        slope, icpt = np.polyfit(mr[j : j + w + 1], c[j : j + w + 1], 1)
        upper = icpt  # equivalent line at mr = 0 %
        lower = icpt + slope * 100.0  # and at mr = 100 %
        rk = upper - lower
        mr1 = float(self.ratio(upper))
        mr2 = float(self.ratio(lower))
        # Areas of the peak and valley regions (µm·%), exact sums over the sorted points.
        above = self.z_desc[self.z_desc > upper] - upper
        below = lower - self.z_desc[self.z_desc < lower]
        a1 = above.sum() * 100.0 / self.n
        a2 = below.sum() * 100.0 / self.n
        rpk = 2.0 * a1 / mr1 if mr1 > 0 else 0.0  # ISO 13565-2 §4.5: triangle of equal area
        rvk = 2.0 * a2 / (100.0 - mr2) if mr2 < 100 else 0.0
        return {"Rk": float(rk), "Rpk": float(rpk), "Rvk": float(rvk), "Mr1": mr1, "Mr2": mr2,
                "upper_um": float(upper), "lower_um": float(lower)}

    def section_height_difference(self, p_pct: float, q_pct: float) -> float:
        """Rdc / Sdc: ``height(p) − height(q)`` (µm), ISO 21920-2 §4.5.4 / ISO 25178-2 §4.4.3."""
        if not (0 <= p_pct < q_pct <= 100):
            raise InputError("material ratios", f"need 0 ≤ p < q ≤ 100 %, got p={p_pct}, q={q_pct}")
        return float(self.height(p_pct) - self.height(q_pct))
