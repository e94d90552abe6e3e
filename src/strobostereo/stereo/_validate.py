"""Input checks and image conversions shared by the matchers."""

from __future__ import annotations

import cv2
import numpy as np

from strobostereo.core.errors import InputError


def as_grey_float(name: str, img, allow_nan: bool = False) -> np.ndarray:
    """Return ``img`` as a 2-D float64 grey image; colour (H, W, 3|4) is converted with BT.601 weights.

    Raises :class:`InputError` on a wrong rank, an empty image or (unless ``allow_nan``) NaN/inf.
    ``allow_nan`` is for internally rectified images, whose out-of-view border is NaN.
    """
    a = np.asarray(img)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        a = a[..., :3].astype(np.float64) @ np.array([0.114, 0.587, 0.299])  # OpenCV BGR order
    elif a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim != 2:
        raise InputError(name, f"must be a 2-D grey or 3-channel colour image, got shape {a.shape}")
    if a.shape[0] < 8 or a.shape[1] < 8:
        raise InputError(name, f"is too small ({a.shape[1]}×{a.shape[0]} px)")
    if a.dtype.kind not in "uif":
        raise InputError(name, f"has unsupported pixel type {a.dtype}")
    a = a.astype(np.float64, copy=False)
    if not allow_nan and not np.all(np.isfinite(a)):
        bad = int(np.count_nonzero(~np.isfinite(a)))
        raise InputError(name, f"contains {bad} non-finite pixel(s) (NaN or inf)")
    return a


def check_pair(left: np.ndarray, right: np.ndarray) -> None:
    if left.shape != right.shape:
        raise InputError(
            "stereo pair",
            f"left is {left.shape[1]}×{left.shape[0]} px but right is {right.shape[1]}×{right.shape[0]} px",
        )


def to_uint8_pair(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scale both images with one common linear map to uint8 (SGBM/BM accept 8-bit only).

    One map for both views keeps their photometric relation; NaN (out of view) becomes 0.
    """
    if left.dtype == np.uint8 and right.dtype == np.uint8:
        return left, right
    fl, fr = np.asarray(left, np.float32), np.asarray(right, np.float32)
    lo = float(min(np.nanmin(fl), np.nanmin(fr)))
    hi = float(max(np.nanmax(fl), np.nanmax(fr)))
    scale = 255.0 / (hi - lo) if hi > lo else 1.0
    out = []
    for f in (fl, fr):
        g = cv2.convertScaleAbs(np.nan_to_num(f - lo, nan=0.0), alpha=scale)  # saturating, rounds
        out.append(g)
    return out[0], out[1]


def noise_sigma(img: np.ndarray) -> float:
    """Immerkær's fast noise estimate (CVIU 64(2), 1996), in the image's grey units.

    Integer images are floored at the quantisation noise 1/√12 of one grey level. On strong
    fine texture (speckle) the estimate includes some texture, so it errs high (conservative).
    """
    a = np.asarray(img)
    h0, w0 = a.shape[:2]
    if h0 * w0 > 200_000:  # the central quarter is plenty for one number and 4× cheaper
        a = a[h0 // 4 : h0 - h0 // 4, w0 // 4 : w0 - w0 // 4]
    f = a if a.dtype == np.uint8 else np.nan_to_num(a.astype(np.float32))
    k = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    r = cv2.filter2D(f, cv2.CV_32F, k, borderType=cv2.BORDER_REFLECT)[1:-1, 1:-1]
    h, w = r.shape
    s = float(np.sqrt(np.pi / 2.0) * np.abs(r).sum(dtype=np.float64) / (6.0 * h * w))
    return max(s, 1.0 / np.sqrt(12.0)) if a.dtype.kind in "ui" else s


def predicted_sigma_px(img: np.ndarray, window: int, noise: float | None = None) -> np.ndarray:
    """Noise-limited disparity std of a ``window``² subset, σ_d = √2·σ_n / √SSSIG (Pan et al. 2008).

    SSSIG is the sum of squared horizontal intensity gradients over the subset. Used to mark
    textureless regions invalid instead of letting a matcher invent disparity there.
    """
    a = np.asarray(img)
    f = a if a.dtype == np.uint8 else np.nan_to_num(a.astype(np.float32))
    gx = cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=1, scale=0.5, borderType=cv2.BORDER_REFLECT)  # central diff
    sssig = cv2.sqrBoxFilter(gx, cv2.CV_32F, (window, window), normalize=False, borderType=cv2.BORDER_REFLECT)
    n = noise_sigma(img) if noise is None else noise
    with np.errstate(divide="ignore"):
        return (np.sqrt(2.0) * n / np.sqrt(np.maximum(sssig, 0.0))).astype(np.float32)
