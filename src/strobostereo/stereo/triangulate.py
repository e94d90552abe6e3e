"""Triangulation of rectified disparities with the full calibrated model, and σ propagation.

A rectified left pixel (x, y) with disparity d (left x ↔ right x − d, raw rectified px, so the
principal-point offset ``doffs`` of a ``flags=0`` rectification is inside ``Q``) maps to

    [a, b, c, w]ᵀ = Q · [x, y, d, 1]ᵀ,   X_rect = (a, b, c) / w                (OpenCV reprojectImageTo3D)

and to the left camera frame by X_left = R1ᵀ · X_rect (``R1`` rotates left-camera into rectified
coordinates). Lens distortion is handled by the rectification maps (seed eqs 4–8), so this is the
full model, not Z = f·B/d alone. With a, b, c independent of d,

    ∂X/∂d = −X · Q[3, 2] / w                                                 (1-σ: |∂X/∂d|·σ_d)
"""

from __future__ import annotations

import cv2
import numba as nb
import numpy as np

from strobostereo.calibration.rectify import Rectification
from strobostereo.core.camera import StereoCalibration


def reproject(x: np.ndarray, y: np.ndarray, d: np.ndarray, rect: Rectification
              ) -> tuple[np.ndarray, np.ndarray]:
    """Rectified (x, y, d) → points in the **left camera** frame (mm) and ∂X/∂d (mm/px), shape (..., 3)."""
    Q = rect.Q
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    d = np.asarray(d, np.float64)
    a = Q[0, 0] * x + Q[0, 1] * y + Q[0, 2] * d + Q[0, 3]
    b = Q[1, 0] * x + Q[1, 1] * y + Q[1, 2] * d + Q[1, 3]
    c = Q[2, 0] * x + Q[2, 1] * y + Q[2, 2] * d + Q[2, 3]
    w = Q[3, 0] * x + Q[3, 1] * y + Q[3, 2] * d + Q[3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        Xr = np.stack([a / w, b / w, c / w], axis=-1)
        dXr = -Xr * (Q[3, 2] / w)[..., None]
    R1t = rect.R1.T
    return Xr @ R1t.T, dXr @ R1t.T  # row-vector form of X_left = R1ᵀ X_rect


@nb.njit(cache=True, inline="always")
def _point(dv, rb, i, j, rd, w0, wd, sd):
    """X = (rb + d·rd) / (w0 + d·wd) at (i, j); σ_Z = |∂Z/∂d|·σ_d = |(rd_z − Z·wd) / w|·σ_d.

    Returns (ok, x, y, z, σ_Z); ok is False (and the rest NaN) where d is not finite or the ray is
    at infinity. A pure function returning values (not storing into the callers' arrays) lets
    numba vectorise the callers' loops: 7× faster than the storing version on 640×480."""
    ww = w0 + dv * wd
    if not np.isfinite(dv) or ww == 0.0:
        return False, np.nan, np.nan, np.nan, np.nan
    iw = 1.0 / ww
    z = (rb[i, j, 2] + dv * rd[2]) * iw
    return True, (rb[i, j, 0] + dv * rd[0]) * iw, (rb[i, j, 1] + dv * rd[1]) * iw, z, abs((rd[2] - z * wd) * iw) * sd


@nb.njit(cache=True, inline="always")
def _put(xyz, sig_z, i, j, x, y, z, s):
    xyz[i, j, 0] = x
    xyz[i, j, 1] = y
    xyz[i, j, 2] = z
    sig_z[i, j] = s


@nb.njit(cache=True, nogil=True)  # serial: memory-bound; nogil so that pairs overlap in threads
def _triangulate_grid(d, rb, rd, w0, wd, sig_d, has_sig, xyz, sig_z):
    """X = (rb + d·rd) / (w0 + d·wd) per pixel; σ_Z = |∂Z/∂d|·σ_d (NaN without σ_d; module docstring)."""
    h, w = d.shape
    for i in range(h):
        for j in range(w):
            ok, px, py, pz, ps = _point(d[i, j], rb, i, j, rd, w0[i, j], wd, sig_d[i, j] if has_sig else np.nan)
            _put(xyz, sig_z, i, j, px, py, pz, ps)


@nb.njit(cache=True, inline="always", fastmath={"contract", "arcp", "reassoc"})
def _bil(g, x, y):
    ny, nx = g.shape
    if not (x >= 0.0 and y >= 0.0 and x <= nx - 1 and y <= ny - 1):
        return np.nan
    ix = min(int(x), nx - 2)
    iy = min(int(y), ny - 2)
    tx = x - ix
    ty = y - iy
    return ((1 - ty) * ((1 - tx) * g[iy, ix] + tx * g[iy, ix + 1])
            + ty * ((1 - tx) * g[iy + 1, ix] + tx * g[iy + 1, ix + 1]))


@nb.njit(cache=True, nogil=True, fastmath={"contract", "arcp", "reassoc"})  # no "nnan": NaN tests must stay
def _sample_triangulate(disp, conf, sig, has_sig, mx, my, rb, rd, w0, wd, xyz, sig_z, conf_out):
    h, w = mx.shape
    for i in range(h):
        for j in range(w):
            x = mx[i, j]
            y = my[i, j]
            dv = _bil(disp, x, y)
            sd = _bil(sig, x, y) if has_sig else np.nan
            ok, px, py, pz, ps = _point(dv, rb, i, j, rd, w0[i, j], wd, sd)
            _put(xyz, sig_z, i, j, px, py, pz, ps)
            if not ok:
                conf_out[i, j] = 0.0
                continue
            c = _bil(conf, x, y)
            conf_out[i, j] = c if np.isfinite(c) else 0.0


@nb.njit(cache=True)
def _bilinear_plan(mx, my, ny, nx):
    """Per output pixel: flat index of the top-left neighbour in an (ny, nx) grid (−1 outside)
    and the bilinear fractions, exactly as :func:`_bil` computes them."""
    h, w = mx.shape
    idx = np.empty((h, w), np.int32)
    txs = np.zeros((h, w), np.float32)
    tys = np.zeros((h, w), np.float32)
    for i in range(h):
        for j in range(w):
            x = mx[i, j]
            y = my[i, j]
            if not (x >= 0.0 and y >= 0.0 and x <= nx - 1 and y <= ny - 1):
                idx[i, j] = -1
                continue
            ix = min(int(x), nx - 2)
            iy = min(int(y), ny - 2)
            idx[i, j] = iy * nx + ix
            txs[i, j] = x - ix
            tys[i, j] = y - iy
    return idx, txs, tys


@nb.njit(cache=True, inline="always", fastmath={"contract", "arcp", "reassoc"})
def _bil_flat(g, k, nx, tx, ty):
    if k < 0:
        return np.nan
    return ((1 - ty) * ((1 - tx) * g[k] + tx * g[k + 1])
            + ty * ((1 - tx) * g[k + nx] + tx * g[k + nx + 1]))


@nb.njit(cache=True, nogil=True, fastmath={"contract", "arcp", "reassoc"})  # no "nnan": NaN tests must stay
def _sample_triangulate_plan(disp, conf, sig, has_sig, idx, txs, tys, rb, rd, w0, wd, xyz, sig_z, conf_out):
    """:func:`_sample_triangulate` with the bilinear indices/fractions precomputed (same weights)."""
    h, w = idx.shape
    nx = disp.shape[1]
    d = disp.ravel()
    cf = conf.ravel()
    sg = sig.ravel()
    for i in range(h):
        for j in range(w):
            k = idx[i, j]
            tx = txs[i, j]
            ty = tys[i, j]
            dv = _bil_flat(d, k, nx, tx, ty)
            sd = _bil_flat(sg, k, nx, tx, ty) if has_sig else np.nan
            ok, px, py, pz, ps = _point(dv, rb, i, j, rd, w0[i, j], wd, sd)
            _put(xyz, sig_z, i, j, px, py, pz, ps)
            if not ok:
                conf_out[i, j] = 0.0
                continue
            c = _bil_flat(cf, k, nx, tx, ty)
            conf_out[i, j] = c if np.isfinite(c) else 0.0


class GridTriangulator:
    """Triangulation of disparities sampled at fixed rectified positions (mx, my), per pixel.

    Everything that does not depend on d is computed once: with h = Q·[x, y, d, 1]ᵀ =
    b + d·q (q = Q[:, 2]), X_left = R1ᵀ(b₀:₃ + d·q₀:₃) / (b₃ + d·q₃).
    """

    def __init__(self, mx: np.ndarray, my: np.ndarray, rect: Rectification):
        Q = rect.Q
        x = mx.astype(np.float64)
        y = my.astype(np.float64)
        base = np.stack([Q[k, 0] * x + Q[k, 1] * y + Q[k, 3] for k in range(4)], axis=-1)
        R1t = rect.R1.T
        # float32 halves the memory traffic; relative rounding 6e-8 (≈ 0.02 µm at 300 mm)
        self.rb = np.ascontiguousarray(base[..., :3] @ R1t.T, dtype=np.float32)
        self.rd = R1t @ Q[:3, 2]
        self.w0 = np.ascontiguousarray(base[..., 3], dtype=np.float32)
        self.wd = float(Q[3, 2])
        # bilinear sampling plan for (mx, my), built on the first call for a grid shape: the
        # per-pixel floor/clamp/bounds work then happens once per calibration, not per frame
        self._mx, self._my = mx, my
        self._plan = None
        self._plan_shape = None

    def sample_and_triangulate(self, mx, my, disp, conf, sigma_d=None):
        """One pass per left pixel: exact-bilinear sample of the rectified disparity, confidence and
        σ_d at (mx, my) (NaN if a neighbour is NaN), then triangulate. Returns xyz (H, W, 3),
        σ_Z, confidence (0 where invalid), all float32."""
        h, w = mx.shape
        xyz = np.empty((h, w, 3), np.float32)
        sz = np.empty((h, w), np.float32)
        cf = np.empty((h, w), np.float32)
        has_sig = sigma_d is not None
        sd = sigma_d if has_sig else disp
        if mx is self._mx and my is self._my and disp.flags.c_contiguous and conf.flags.c_contiguous \
                and sd.flags.c_contiguous:
            if self._plan_shape != disp.shape:
                self._plan = _bilinear_plan(mx, my, disp.shape[0], disp.shape[1])
                self._plan_shape = disp.shape
            _sample_triangulate_plan(disp, conf, sd, has_sig, *self._plan, self.rb, self.rd, self.w0, self.wd,
                                     xyz, sz, cf)
        else:
            _sample_triangulate(disp, conf, sd, has_sig, mx, my, self.rb, self.rd, self.w0, self.wd, xyz, sz, cf)
        return xyz, sz, cf

    def __call__(self, d: np.ndarray, sigma_d: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) float32 points in the left frame (NaN where d is NaN) and σ_Z (mm)."""
        h, w = d.shape
        xyz = np.empty((h, w, 3), np.float32)
        sz = np.empty((h, w), np.float32)
        has_sig = sigma_d is not None
        _triangulate_grid(d, self.rb, self.rd, self.w0, self.wd, sigma_d if has_sig else d, has_sig, xyz, sz)
        return xyz, sz


def left_pixels_in_rectified(calib: StereoCalibration, rect: Rectification) -> tuple[np.ndarray, np.ndarray]:
    """Where each pixel of the **unrectified** left image lies in the rectified left image (float32 maps)."""
    w, h = calib.image_size
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([xs.ravel(), ys.ravel()], axis=-1).reshape(-1, 1, 2)
    # iterate the inverse distortion to convergence (the default 5 iterations leave ~0.01 px at wide angles)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    und = cv2.undistortPoints(pts, calib.left.camera_matrix, calib.left.dist_coeffs, R=rect.R1, P=rect.P1,
                              criteria=crit) if _has_criteria() else \
        cv2.undistortPoints(pts, calib.left.camera_matrix, calib.left.dist_coeffs, R=rect.R1, P=rect.P1)
    und = und.reshape(h, w, 2).astype(np.float32)
    return np.ascontiguousarray(und[..., 0]), np.ascontiguousarray(und[..., 1])


_CRIT: bool | None = None


def _has_criteria() -> bool:
    global _CRIT
    if _CRIT is None:
        try:
            cv2.undistortPoints(np.zeros((1, 1, 2)), np.eye(3), np.zeros(5), criteria=(3, 5, 1e-6))
            _CRIT = True
        except (cv2.error, TypeError):
            _CRIT = False
    return _CRIT


def sample_rectified(field: np.ndarray, mx: np.ndarray, my: np.ndarray, exact: bool) -> np.ndarray:
    """Bilinear sample of a rectified-grid field at (mx, my); NaN if any of the 4 neighbours is NaN.

    ``exact`` uses true bilinear weights (numba); otherwise cv2.remap, whose weights are quantised
    to 1/32 px (fine for fast mode, not for sub-0.005 px work).
    """
    if exact:
        from strobostereo.stereo.dic import bilinear_sample

        return bilinear_sample(np.asarray(field, np.float64), mx, my)
    return cv2.remap(field.astype(np.float32, copy=False), mx, my, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))
