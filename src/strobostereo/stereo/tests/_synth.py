"""Synthetic test scenes: band-limited speckle, sub-pixel warps and a ray-traced calibrated plane.

Rendering uses quintic-spline sampling of a band-limited speckle texture, so the matcher's cubic
B-spline does not get an exact model of the renderer.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from strobostereo.core.camera import CameraModel, StereoCalibration


def speckle(shape, sigma_px=1.5, seed=0):
    """Band-limited speckle in 0..1: Gaussian-filtered white noise (speckle size ≈ 3–4 px)."""
    rng = np.random.default_rng(seed)
    s = ndimage.gaussian_filter(rng.standard_normal(shape), sigma_px)
    return (s - s.min()) / (s.max() - s.min())


def dic_speckle(shape, size_px=4.0, edge_px=0.8, seed=0):
    """DIC-style speckle in 0..1 (iDICs Good Practices: 3–5 px speckles, ~50 % coverage, soft edges).

    Gaussian-filtered white noise is squashed by a tanh (≈ binary blobs of ``size_px``, half the area
    dark), then blurred by ``edge_px`` so that the edges are soft and the image is band-limited.
    """
    rng = np.random.default_rng(seed)
    g = ndimage.gaussian_filter(rng.standard_normal(shape), size_px / 2.5)
    b = 0.5 * (1 + np.tanh(2.5 * g / g.std()))
    s = ndimage.gaussian_filter(b, edge_px)
    return (s - s.min()) / (s.max() - s.min())


def shifted_pair(shape=(160, 224), d0=10.3, slope=0.0, noise=0.005, seed=0):
    """Left/right pair with known left-view disparity d(x) = d0 + slope·x (left x ↔ right x − d).

    right(x') = S(x' + a + b·x') with b = slope/(1 − slope), a = d0/(1 − slope): then the left pixel x
    matches x' = x − d(x) exactly.
    """
    H, W = shape
    S = speckle((H, W + 2 * int(abs(d0) + abs(slope) * W) + 40), seed=seed)
    ox = 20.0
    ys, xs = np.mgrid[0:H, 0:W].astype(float)
    a, b = d0 / (1 - slope), slope / (1 - slope)
    left = ndimage.map_coordinates(S, [ys, xs + ox], order=5, mode="mirror")
    right = ndimage.map_coordinates(S, [ys, xs + ox + a + b * xs], order=5, mode="mirror")
    rng = np.random.default_rng(seed + 1)
    left = left + rng.normal(0, noise, left.shape)
    right = right + rng.normal(0, noise, right.shape)
    truth = d0 + slope * xs
    return left, right, truth


def make_rig(size=(320, 240), f=600.0, baseline=40.0, toe_deg=3.0, dist=(-0.05, 0.02, 0.0, 0.0, 0.0)):
    """A slightly toed-in stereo rig, right camera at +x, X_right = R X_left + T (mm)."""
    w, h = size
    K = np.array([[f, 0, w / 2 - 0.5 + 3.2], [0, f * 1.001, h / 2 - 0.5 - 2.1], [0, 0, 1]])
    K2 = K.copy()
    K2[0, 2] -= 5.0
    d = np.array(dist, float)
    R, _ = cv2.Rodrigues(np.array([0.004, -np.deg2rad(toe_deg), 0.002]))
    C2 = np.array([baseline, 0.5, 0.8])  # right camera centre in the left frame
    T = -R @ C2
    return StereoCalibration(CameraModel(K, d, size), CameraModel(K2, d * 0.8, size), R, T)


def render_plane(calib: StereoCalibration, z0=300.0, tilt=(0.05, -0.03), tex_mm=0.4, seed=3, noise=0.004):
    """Ray-trace the plane Z = z0 + tx·X + ty·Y (left frame, mm) with a speckle texture of ``tex_mm``/px.

    Returns left, right float images (0..1 + noise) and the true depth Z on the left grid.
    """
    w, h = calib.image_size
    tx, ty = tilt
    span = 1.6 * z0 * w / calib.left.fx
    n = int(span / tex_mm) + 8
    tex = speckle((n, n), sigma_px=1.8, seed=seed)
    rng = np.random.default_rng(seed + 7)

    def view(cam, Rw, Cw):
        xs, ys = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        pts = np.stack([xs.ravel(), ys.ravel()], -1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        nrm = cv2.undistortPointsIter(pts, cam.camera_matrix, cam.dist_coeffs, None, None, crit) \
            if hasattr(cv2, "undistortPointsIter") else \
            cv2.undistortPoints(pts, cam.camera_matrix, cam.dist_coeffs, criteria=crit)
        nrm = nrm.reshape(-1, 2)
        rays = np.concatenate([nrm, np.ones((nrm.shape[0], 1))], 1) @ Rw  # camera → left frame: Rᵀ r
        # plane: Z − tx X − ty Y = z0 ; point = Cw + s·ray
        nvec = np.array([-tx, -ty, 1.0])
        s = (z0 - nvec @ Cw) / (rays @ nvec)
        P = Cw + s[:, None] * rays
        u = P[:, 0] / tex_mm + n / 2
        v = P[:, 1] / tex_mm + n / 2
        img = ndimage.map_coordinates(tex, [v, u], order=5, mode="mirror").reshape(h, w)
        return img + rng.normal(0, noise, img.shape), P[:, 2].reshape(h, w)

    left, zl = view(calib.left, np.eye(3), np.zeros(3))
    C2 = -calib.R.T @ calib.T
    right, _ = view(calib.right, calib.R, C2)
    return left, right, zl
