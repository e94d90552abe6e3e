"""A virtual spindle with speed ripple and index-pulse jitter, and its quadrature encoder.

Speed model: f(t) = f0·(1 + a·cos(2π·f_r·t + φ)) rev/s, so the unwrapped angle is
θ(t) = 360·[f0·t + f0·a/(2π·f_r)·(sin(2π·f_r·t + φ) − sin φ)] deg (the integral of f).
The index pulse Z of revolution r is seen ``ε_r`` counts late (ε_r ~ N(0, σ²), fixed per
revolution), so the count the controller reads is ``floor((θ/360 − r − ε_r/CPR)·CPR)``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from strobostereo.core.errors import InputError


class VirtualSpindle:
    """Spindle + encoder driven by a virtual clock (seconds).

    Parameters
    ----------
    rpm : float
        Mean speed, rev/min (> 0).
    counts_per_rev : int
        Encoder counts per revolution after decoding (lines × 1/2/4).
    ripple_pct : float
        Peak speed ripple a in % of the mean speed.
    ripple_hz : float
        Ripple frequency f_r.
    index_jitter_counts : float
        1-σ jitter ε of the index pulse, in encoder counts.
    seed : int
        Seed of the jitter sequence (deterministic).
    """

    def __init__(self, rpm: float, counts_per_rev: int = 8192, ripple_pct: float = 0.5,
                 ripple_hz: float = 2.0, index_jitter_counts: float = 0.2, seed: int = 0):
        if not (isinstance(rpm, (int, float)) and math.isfinite(rpm) and rpm > 0):
            raise InputError("rpm", f"must be a finite number > 0 rev/min, got {rpm!r}")
        if int(counts_per_rev) != counts_per_rev or counts_per_rev < 4:
            raise InputError("counts_per_rev", f"must be an integer ≥ 4, got {counts_per_rev!r}")
        if not 0 <= ripple_pct < 50:
            raise InputError("ripple_pct", f"must be in [0, 50) %, got {ripple_pct}")
        self.rpm = float(rpm)
        self.counts_per_rev = int(counts_per_rev)
        self.ripple = ripple_pct / 100.0
        self.ripple_hz = float(ripple_hz)
        self.index_jitter_counts = float(index_jitter_counts)
        self._phi = 0.7  # arbitrary fixed ripple phase
        self._rng = np.random.default_rng(seed)
        self._jitter: dict[int, float] = {}

    @property
    def f0(self) -> float:
        return self.rpm / 60.0

    def revs_at(self, t_s: float) -> float:
        """Unwrapped revolutions at t (0 at t = 0, the spindle's index position)."""
        w = 2 * math.pi * self.ripple_hz
        rip = 0.0 if self.ripple == 0 or w == 0 else self.f0 * self.ripple / w * (
            math.sin(w * t_s + self._phi) - math.sin(self._phi))
        return self.f0 * t_s + rip

    def angle_deg_at(self, t_s: float) -> float:
        return 360.0 * self.revs_at(t_s)

    def index_jitter(self, revolution: int) -> float:
        """ε_r in counts for revolution r (drawn once, then fixed)."""
        if revolution not in self._jitter:
            self._jitter[revolution] = float(self._rng.normal(0.0, self.index_jitter_counts))
        return self._jitter[revolution]

    def index_revs(self, revolution: int) -> float:
        """True position (unwrapped revolutions) of the index pulse that starts ``revolution``."""
        return revolution + self.index_jitter(revolution) / self.counts_per_rev

    def position_at(self, t_s: float) -> tuple[int, int]:
        """(revolution, count) the encoder reports at t: the quadrature count reset by Z."""
        revs = self.revs_at(t_s)
        r = math.floor(revs)
        if revs >= self.index_revs(r + 1):  # Z of the next revolution came early (ε < 0)
            r += 1
        elif revs < self.index_revs(r):  # Z of this revolution not yet seen (ε > 0)
            r -= 1
        c = math.floor((revs - self.index_revs(r)) * self.counts_per_rev)
        return r, min(max(c, 0), self.counts_per_rev - 1)

    def time_at_position(self, revolution: int, count: int, after_s: float = 0.0) -> float:
        """First time ≥ after_s at which the encoder reaches (revolution, count)."""
        target = self.index_revs(revolution) + (count + 1e-3) / self.counts_per_rev
        return self.time_at_revs(target, after_s)

    def time_at_revs(self, revs: float, after_s: float = 0.0) -> float:
        if self.revs_at(after_s) >= revs:
            return after_s
        fmin = self.f0 * (1 - self.ripple)
        hi = after_s + (revs - self.revs_at(after_s)) / fmin + 1e-9
        return brentq(lambda t: self.revs_at(t) - revs, after_s, hi, xtol=1e-13, rtol=1e-15)

    def time_at_angle(self, angle_deg: float, after_s: float = 0.0) -> float:
        return self.time_at_revs(angle_deg / 360.0, after_s)
