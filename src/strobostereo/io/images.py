"""Image reading and writing with clear errors, and atomic PNG writes (8- or 16-bit)."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from strobostereo.core.errors import InputError
from strobostereo.io.atomic import atomic_path


def read_image(path: str | os.PathLike, grayscale: bool = True) -> np.ndarray:
    """Read an image as stored (8/16-bit), greyscale by default (palette PNGs go through the palette).

    Raises :class:`InputError` naming the file when it is missing, unreadable or truncated.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(str(p), "image file not found")
    data = np.fromfile(p, dtype=np.uint8)
    if data.size == 0:
        raise InputError(str(p), "image file is empty")
    flags = cv2.IMREAD_ANYDEPTH | (cv2.IMREAD_GRAYSCALE if grayscale else cv2.IMREAD_COLOR)
    img = cv2.imdecode(data, flags)
    if img is None:
        raise InputError(str(p), "not a readable image (corrupt, truncated or unsupported format)")
    if _looks_truncated(p, data):
        raise InputError(str(p), "image file is truncated")
    return img


def _looks_truncated(p: Path, data: np.ndarray) -> bool:
    # OpenCV decodes truncated JPEG/PNG with a warning and grey fill; check the end markers ourselves.
    ext = p.suffix.lower()
    if ext in (".jpg", ".jpeg"):
        tail = data[-32:].tobytes()
        return b"\xff\xd9" not in tail
    if ext == ".png":
        return not data[-12:].tobytes().startswith(b"\x00\x00\x00\x00IEND")
    return False


def write_png_atomic(path: str | os.PathLike, img: np.ndarray) -> Path:
    """Write an 8- or 16-bit PNG atomically (a crash never leaves a half-written frame)."""
    img = np.asarray(img)
    if img.dtype not in (np.uint8, np.uint16):
        raise InputError(str(path), f"PNG needs uint8 or uint16 pixels, got {img.dtype}")
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise InputError(str(path), "PNG encoding failed")
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())
    return Path(path)
