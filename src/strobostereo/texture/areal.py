"""Areal field parameters of ISO 25178-2:2021 on masked, NaN-aware height maps.

All parameters are evaluated over the *valid* points: finite heights inside ``mask`` (when given).
Heights are first referred to a reference surface (``level``): ``"plane"`` (default) removes the
least-squares plane fitted to the valid points (the F-operator for a nominally flat surface),
``"mean"`` only removes the mean. Then

* Sa, Sq, Ssk, Sku, Sp, Sv, Sz (§4.1): moments and extremes of the valid heights (Sz = Sp + Sv);
* Sdq (§4.3.2): rms gradient, forward differences along x and y, each over the pairs of valid
  neighbours: ``√(mean (Δz/Δx)² + mean (Δz/Δy)²)``;
* Sdr (§4.3.3): developed area ratio (%), each grid cell with four valid corners split into two
  triangles along both diagonals and the two areas averaged (ISO 25178-2:2021 Annex D eq. D.15);
* Sal, Str (§4.2): from the linear (non-circular) autocorrelation computed by FFT and divided by
  the number of overlapping valid pairs at each lag (unbiased, NaN-aware). The region around the
  origin where ACF > s·ACF(0) (s = 0.2, ISO 25178-3) is found; the decay distance in each
  direction is the threshold crossing interpolated linearly between the last pixel inside and
  the first outside; Sal is the shortest, Str = shortest/longest. Str is NaN when the region
  reaches the border (the ACF does not decay in some direction within the field);
* Std (§4.3.4): angle of the maximum of the angular power spectrum (squared FFT amplitude
  accumulated in 0.5° bins), measured counter-clockwise from +x with y pointing *up* the map
  (row 0 at the top), in [0°, 180°). It is the direction of the dominant spatial-frequency
  vector, i.e. perpendicular to the lay (grooves along x give 90°). Missing points are set to
  the mean before the transform;
* Smr(c), Sdc(p, q), Sk, Spk, Svk, Smr1, Smr2 (§4.4, ISO 13565-2 method on the areal material
  ratio curve), see :mod:`strobostereo.texture.material`. Smr(c) uses c (µm) above the mean plane.

Heavy kernels are numba (``cache=True``) or FFT (``scipy.fft`` with all cores).
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit
from scipy import fft as sfft
from scipy import ndimage

from strobostereo.core.errors import InputError
from strobostereo.core.maps import HeightMap
from strobostereo.texture.material import MaterialCurve

UNITS = {"Sa": "um", "Sq": "um", "Sp": "um", "Sv": "um", "Sz": "um", "Ssk": "1", "Sku": "1", "Sdq": "rad",
         "Sdr": "%", "Sal": "mm", "Str": "1", "Std": "deg", "Smr": "%", "Sdc": "um", "Sk": "um", "Spk": "um",
         "Svk": "um", "Smr1": "%", "Smr2": "%"}
HEIGHT = ("Sa", "Sq", "Sp", "Sv", "Sz", "Ssk", "Sku")
LEVELS = ("plane", "mean")
_WORKERS = max(1, os.cpu_count() or 1)


# --- preparation -----------------------------------------------------------------------------------

@njit(cache=True)
def _plane_sums(z):
    h, w = z.shape
    s = np.zeros(9)  # n, Σx, Σy, Σxx, Σxy, Σyy, Σz, Σxz, Σyz (x = column, y = row index)
    for i in range(h):
        for j in range(w):
            v = z[i, j]
            if np.isfinite(v):
                x = j - 0.5 * w
                y = i - 0.5 * h
                s[0] += 1.0
                s[1] += x
                s[2] += y
                s[3] += x * x
                s[4] += x * y
                s[5] += y * y
                s[6] += v
                s[7] += x * v
                s[8] += y * v
    return s


@njit(cache=True)
def _subtract_plane(z, c0, cx, cy, out):
    h, w = z.shape
    for i in range(h):
        y = i - 0.5 * h
        for j in range(w):
            out[i, j] = z[i, j] - (c0 + cx * (j - 0.5 * w) + cy * y)


def prepare(hmap: HeightMap, level: str = "plane", mask=None) -> np.ndarray:
    """Heights (µm) referred to the reference surface, NaN at invalid points.

    Raises :class:`InputError` when no valid point is left (an all-NaN or fully masked map) or
    ``level`` is unknown.
    """
    if level not in LEVELS:
        raise InputError("level", f"must be one of {LEVELS}, got {level!r}")
    z = np.asarray(hmap.height_um, dtype=np.float64)
    m = hmap.mask if mask is None else mask
    if m is not None:
        m = np.asarray(m, dtype=bool)
        if m.shape != z.shape:
            raise InputError("mask", f"shape {m.shape} differs from the height map {z.shape}")
        z = np.where(m, z, np.nan)
    s = _plane_sums(z)
    n = s[0]
    if n == 0:
        raise InputError("height map", "has no valid point (all NaN or masked); nothing to evaluate")
    if n < 3:
        raise InputError("height map", f"has only {int(n)} valid point(s); at least 3 are needed")
    out = np.empty_like(z)
    if level == "mean":
        _subtract_plane(z, s[6] / n, 0.0, 0.0, out)
        return out
    A = np.array([[s[0], s[1], s[2]], [s[1], s[3], s[4]], [s[2], s[4], s[5]]])
    b = np.array([s[6], s[7], s[8]])
    try:
        c = np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        raise InputError("height map", "valid points are collinear; a plane cannot be fitted (use level='mean')") from None
    _subtract_plane(z, c[0], c[1], c[2], out)
    return out


# --- height parameters (§4.1) ----------------------------------------------------------------------

@njit(cache=True)
def _moments(z):
    n = 0
    s1 = 0.0
    for v in z.flat:
        if np.isfinite(v):
            n += 1
            s1 += v
    mu = s1 / n
    sa = s2 = s3 = s4 = 0.0
    mx = -np.inf
    mn = np.inf
    for v in z.flat:
        if np.isfinite(v):
            d = v - mu
            dd = d * d
            sa += abs(d)
            s2 += dd
            s3 += dd * d
            s4 += dd * dd
            if d > mx:
                mx = d
            if d < mn:
                mn = d
    return n, sa / n, s2 / n, s3 / n, s4 / n, mx, mn


def height_parameters(z_ref: np.ndarray) -> dict:
    """Sa, Sq, Sp, Sv, Sz, Ssk, Sku of referred heights (NaN = invalid)."""
    n, sa, m2, m3, m4, mx, mn = _moments(np.ascontiguousarray(z_ref))
    sq = math.sqrt(m2)
    return {"Sa": sa, "Sq": sq, "Sp": mx, "Sv": -mn, "Sz": mx - mn,
            "Ssk": m3 / sq**3 if sq > 0 else math.nan, "Sku": m4 / sq**4 if sq > 0 else math.nan}


# --- hybrid parameters (§4.3) ----------------------------------------------------------------------

@njit(cache=True)
def _sdq(z, dx, dy):
    h, w = z.shape
    sx = 0.0
    nx = 0
    sy = 0.0
    ny = 0
    for i in range(h):
        for j in range(w):
            v = z[i, j]
            if not np.isfinite(v):
                continue
            if j + 1 < w:
                u = z[i, j + 1]
                if np.isfinite(u):
                    g = (u - v) / dx
                    sx += g * g
                    nx += 1
            if i + 1 < h:
                u = z[i + 1, j]
                if np.isfinite(u):
                    g = (u - v) / dy
                    sy += g * g
                    ny += 1
    if nx == 0 or ny == 0:
        return np.nan
    return math.sqrt(sx / nx + sy / ny)


@njit(cache=True)
def _sdr(z, dx, dy):
    h, w = z.shape
    cz = (dx * dy) ** 2
    total = 0.0
    cells = 0
    for i in range(h - 1):
        for j in range(w - 1):
            a = z[i, j]
            b = z[i, j + 1]
            c = z[i + 1, j]
            d = z[i + 1, j + 1]
            if not (np.isfinite(a) and np.isfinite(b) and np.isfinite(c) and np.isfinite(d)):
                continue
            xb = (dy * (b - a)) ** 2  # x edge at the bottom (row i) and top (row i+1)
            xt = (dy * (d - c)) ** 2
            yl = (dx * (c - a)) ** 2  # y edge at the left (col j) and right (col j+1)
            yr = (dx * (d - b)) ** 2
            total += 0.25 * (math.sqrt(xb + yl + cz) + math.sqrt(xb + yr + cz)
                             + math.sqrt(xt + yr + cz) + math.sqrt(xt + yl + cz))
            cells += 1
    if cells == 0:
        return np.nan
    return (total / (cells * dx * dy) - 1.0) * 100.0


def sdq(z_ref, dx_um: float, dy_um: float) -> float:
    """Sdq (rad) of referred heights in µm on a grid spaced dx_um, dy_um (µm)."""
    return float(_sdq(np.ascontiguousarray(z_ref), dx_um, dy_um))


def sdr(z_ref, dx_um: float, dy_um: float) -> float:
    """Sdr (%) per ISO 25178-2:2021 eq. D.15 over cells with four valid corners."""
    return float(_sdr(np.ascontiguousarray(z_ref), dx_um, dy_um))


# --- spatial parameters (§4.2) ---------------------------------------------------------------------

def autocorrelation(z_ref: np.ndarray) -> np.ndarray:
    """Unbiased linear ACF, lags −(n−1)..(n−1) on each axis, origin at the centre, NaN-aware."""
    valid = np.isfinite(z_ref)
    h, w = z_ref.shape
    zf = np.where(valid, z_ref, 0.0)
    shape = (sfft.next_fast_len(2 * h - 1, real=True), sfft.next_fast_len(2 * w - 1, real=True))
    F = sfft.rfft2(zf, s=shape, workers=_WORKERS)
    acf = sfft.irfft2(F * np.conj(F), s=shape, workers=_WORKERS)
    del F
    if valid.all():
        ly = h - np.abs(np.arange(-(h - 1), h))
        lx = w - np.abs(np.arange(-(w - 1), w))
        acf = np.roll(np.roll(acf, h - 1, axis=0), w - 1, axis=1)[: 2 * h - 1, : 2 * w - 1]
        acf /= ly[:, None]
        acf /= lx[None, :]
        return acf
    M = sfft.rfft2(valid.astype(np.float64), s=shape, workers=_WORKERS)
    cnt = sfft.irfft2(M * np.conj(M), s=shape, workers=_WORKERS)
    acf = np.roll(np.roll(acf, h - 1, axis=0), w - 1, axis=1)[: 2 * h - 1, : 2 * w - 1]
    cnt = np.roll(np.roll(cnt, h - 1, axis=0), w - 1, axis=1)[: 2 * h - 1, : 2 * w - 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(cnt > 0.5, acf / np.maximum(cnt, 1.0), np.nan)
    return out


def decay_lengths(acf: np.ndarray, dx_mm: float, dy_mm: float, s: float = 0.2):
    """(shortest, longest, decays_within_field) decay distances (mm) of the ACF to s·ACF(0)."""
    cy, cx = acf.shape[0] // 2, acf.shape[1] // 2
    thr = s * acf[cy, cx]
    inside = np.nan_to_num(acf, nan=-np.inf) > thr
    labels, _ = ndimage.label(inside)
    region = labels == labels[cy, cx]
    touches = region[0].any() or region[-1].any() or region[:, 0].any() or region[:, -1].any()
    # boundary pairs (inside → outside neighbour) along the 4 axes; linear crossing between them
    d_all = []
    for ax, sh in ((0, 1), (0, -1), (1, 1), (1, -1)):
        nb = np.roll(region, -sh, axis=ax)
        pair = region & ~nb
        if ax == 0:
            pair[-1 if sh == 1 else 0, :] = False
        else:
            pair[:, -1 if sh == 1 else 0] = False
        ii, jj = np.nonzero(pair)
        if ii.size == 0:
            continue
        i2, j2 = (ii + sh, jj) if ax == 0 else (ii, jj + sh)
        a_in, a_out = acf[ii, jj], acf[i2, j2]
        t = np.clip((a_in - thr) / (a_in - a_out), 0.0, 1.0)
        t = np.where(np.isfinite(t), t, 0.0)
        yy = (ii - cy + t * (i2 - ii)) * dy_mm
        xx = (jj - cx + t * (j2 - jj)) * dx_mm
        d_all.append(np.hypot(xx, yy))
    if not d_all:
        return math.nan, math.nan, False
    d = np.concatenate(d_all)
    return float(d.min()), float(d.max()), not touches


def sal_str(z_ref, dx_mm: float, dy_mm: float, s: float = 0.2) -> tuple[float, float]:
    """(Sal in mm, Str) from the ACF, ISO 25178-2 §4.2.1–4.2.2, threshold s (ISO 25178-3: 0.2)."""
    acf = autocorrelation(z_ref)
    short, long_, ok = decay_lengths(acf, dx_mm, dy_mm, s)
    return short, (short / long_ if ok and long_ > 0 else math.nan)


def angular_spectrum(z_ref, dx_mm: float, dy_mm: float, step_deg: float = 0.5, power: bool = True):
    """(angles_deg, spectrum): FFT power (or amplitude) accumulated in angular bins (§3.2.15)."""
    z = np.where(np.isfinite(z_ref), z_ref, 0.0)  # referred heights: missing points at the mean
    h, w = z.shape
    F = sfft.rfft2(z, workers=_WORKERS)
    a = np.abs(F)
    del F
    wt = a * a if power else a
    wt[:, 1 : (w + 1) // 2] *= 2.0  # half plane: columns 1..⌈w/2⌉−1 stand for ±f (same angle mod 180)
    fy = sfft.fftfreq(h, d=dy_mm)
    fx = sfft.rfftfreq(w, d=dx_mm)
    theta = np.mod(np.degrees(np.arctan2(-fy[:, None], fx[None, :])), 180.0)  # y up the map
    nb = int(round(180.0 / step_deg))
    idx = np.minimum((theta / step_deg).astype(np.int64), nb - 1)
    wt[0, 0] = 0.0
    spec = np.bincount(idx.ravel(), weights=wt.ravel(), minlength=nb)
    return np.arange(nb) * step_deg, spec


def std(z_ref, dx_mm: float, dy_mm: float, step_deg: float = 0.5) -> float:
    """Std (deg), ISO 25178-2 §4.3.4: angle of the maximum of the angular power spectrum."""
    ang, spec = angular_spectrum(z_ref, dx_mm, dy_mm, step_deg)
    return float(ang[int(np.argmax(spec))])


# --- functional parameters (§4.4) ------------------------------------------------------------------

def material_parameters(z_ref, smr_c_um: float = 0.0, sdc_pct=(2.5, 50.0)) -> dict:
    """Smr(c), Sdc(p, q), Sk, Spk, Svk, Smr1, Smr2 from the areal material ratio curve."""
    v = z_ref[np.isfinite(z_ref)]
    mc = MaterialCurve(v)
    core = mc.core()
    return {"Smr": float(mc.ratio(smr_c_um)), "Sdc": mc.section_height_difference(*sdc_pct), "Sk": core["Rk"],
            "Spk": core["Rpk"], "Svk": core["Rvk"], "Smr1": core["Mr1"], "Smr2": core["Mr2"]}


# --- public entry points ---------------------------------------------------------------------------

def areal_parameter(hmap: HeightMap, name: str, level: str = "plane", **kw) -> float:
    """One ISO 25178-2 parameter of ``hmap`` (computed from scratch; see :func:`areal_parameters`)."""
    return areal_parameters(hmap, names=[name], level=level, **kw)[name]


def areal_parameters(hmap: HeightMap, names=None, level: str = "plane", mask=None, s: float = 0.2,
                     smr_c_um: float = 0.0, sdc_pct=(2.5, 50.0)) -> dict:
    """ISO 25178-2 field parameters of a height map; returns ``{name: value}`` (units: :data:`UNITS`).

    Parameters
    ----------
    hmap : HeightMap
        Heights in µm, spacings in mm; NaN = missing; ``hmap.mask`` (or ``mask``) = evaluation area.
    names : iterable of str, optional
        Subset of :data:`UNITS` (all by default). Only what is asked for is computed.
    level : {"plane", "mean"}
        Reference surface (see module docstring).
    s : float
        ACF threshold for Sal/Str (ISO 25178-3 default 0.2).
    smr_c_um, sdc_pct
        Height for Smr(c) above the mean plane; (p, q) material ratios (%) for Sdc.

    Raises
    ------
    InputError
        All-NaN / fully masked map, unknown parameter or level.
    """
    want = list(UNITS) if names is None else list(names)
    bad = [n for n in want if n not in UNITS]
    if bad:
        raise InputError("parameter", f"unknown areal parameter(s) {bad}; known: {list(UNITS)}")
    z = prepare(hmap, level=level, mask=mask)
    out: dict = {}
    if any(n in HEIGHT for n in want):
        out.update(height_parameters(z))
    dx_um, dy_um = hmap.dx_mm * 1e3, hmap.dy_mm * 1e3
    if "Sdq" in want:
        out["Sdq"] = sdq(z, dx_um, dy_um)
    if "Sdr" in want:
        out["Sdr"] = sdr(z, dx_um, dy_um)
    if "Sal" in want or "Str" in want:
        out["Sal"], out["Str"] = sal_str(z, hmap.dx_mm, hmap.dy_mm, s)
    if "Std" in want:
        out["Std"] = std(z, hmap.dx_mm, hmap.dy_mm)
    if any(n in ("Smr", "Sdc", "Sk", "Spk", "Svk", "Smr1", "Smr2") for n in want):
        out.update(material_parameters(z, smr_c_um, sdc_pct))
    return {n: out[n] for n in want}
