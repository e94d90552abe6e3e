"""Consistency checks of rendered frames against their own ground truth.

:func:`warp_right_to_left` maps the right image into the left view through the true left depth
(spline resampling, ``scipy.ndimage.map_coordinates(order=3)``; not ``cv2.remap``, whose cubic
kernel on a 1/32 px grid alone adds 0.02–0.03 px, see NOTES). :func:`residual_shift_px` then
measures what shift is left between the warped right and the left image, block by block, with
the gradient (Lucas–Kanade) estimate under a local gain/offset model (as ZNSSD-type DIC
criteria are invariant to them, Pan 2010).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from strobostereo.twin._kernels import undistort_grid


def camera_vector(model) -> np.ndarray:
    d = np.zeros(12)
    d[: model.dist_coeffs.size] = model.dist_coeffs
    return np.concatenate([[model.fx, model.fy, model.cx, model.cy], d])


def left_points_mm(frame, rig) -> np.ndarray:
    """(H, W, 3) 3-D points of the left depth truth in the left camera frame (NaN where none)."""
    h, w = frame.depth_left_mm.shape
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    xy = undistort_grid(uu.ravel(), vv.ravel(), camera_vector(rig.left.model)).reshape(h, w, 2)
    z = frame.depth_left_mm
    return np.dstack([xy * z[..., None], z])


def warp_right_to_left(frame, rig, use_radiance: bool = True, margin: int = 8, occlusion_tol_mm: float | None = 0.01):
    """Right image resampled at the true correspondences of each left pixel.

    Returns (warped, valid): valid excludes pixels without surface, outside the right image, or
    occluded in the right view (its own depth truth disagrees by more than ``occlusion_tol_mm``).
    """
    cal = rig.calibration()
    X = left_points_mm(frame, rig).reshape(-1, 3)
    ok = np.isfinite(X[:, 2])
    Xr = X @ cal.R.T + cal.T
    uvr = np.full((X.shape[0], 2), np.nan)
    uvr[ok] = cal.right.project(Xr[ok])
    h, w = frame.depth_left_mm.shape
    ur, vr = uvr[:, 0].reshape(h, w), uvr[:, 1].reshape(h, w)
    img = frame.radiance_right if use_radiance else frame.pair.right.astype(float)
    coef = ndimage.spline_filter(np.asarray(img, float), order=3)
    coords = [np.nan_to_num(vr), np.nan_to_num(ur)]
    warped = ndimage.map_coordinates(coef, coords, order=3, prefilter=False, mode="nearest")
    zr = ndimage.map_coordinates(np.nan_to_num(frame.depth_right_mm, nan=-1.0), coords, order=1, mode="nearest")
    valid = frame.visible_left & np.isfinite(ur) & (ur > margin) & (ur < w - 1 - margin) & (vr > margin) & (vr < h - 1 - margin)
    if occlusion_tol_mm is not None:
        valid &= np.abs(zr - Xr[:, 2].reshape(h, w)) < occlusion_tol_mm
    valid[:margin] = valid[-margin:] = False
    valid[:, :margin] = valid[:, -margin:] = False
    return warped, valid


def residual_shift_px(left: np.ndarray, warped: np.ndarray, valid: np.ndarray, block: int = 16) -> np.ndarray:
    """Per-block residual shift (N, 2) [dx, dy] px of ``warped`` against ``left`` (fully valid blocks only)."""
    left = np.asarray(left, float)
    gy, gx = np.gradient(left)
    diff = warped - left
    out = []
    h, w = left.shape
    for y0 in range(0, h - block + 1, block):
        for x0 in range(0, w - block + 1, block):
            sl = (slice(y0, y0 + block), slice(x0, x0 + block))
            if not valid[sl].all():
                continue
            A = np.column_stack([gx[sl].ravel(), gy[sl].ravel(), np.ones(block * block), left[sl].ravel()])
            s, *_ = np.linalg.lstsq(A, diff[sl].ravel(), rcond=None)
            out.append(s[:2])
    return np.array(out).reshape(-1, 2)
