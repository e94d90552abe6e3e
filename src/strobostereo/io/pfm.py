"""PFM (portable float map) read/write in Middlebury conventions.

Header ``Pf`` (grey) or ``PF`` (RGB), then ``width height``, then the scale: negative means
little-endian, and its magnitude does not multiply the values. Rows are stored bottom-to-top.
``inf`` marks unknown disparity (Middlebury 2014 / MiddEval3); NaN is written as ``inf``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from strobostereo.core.errors import InputError
from strobostereo.io.atomic import atomic_path


def read_pfm(path: str | os.PathLike) -> np.ndarray:
    """Read a PFM as float32 (H, W) or (H, W, 3), top row first; ``inf`` is kept as ``inf``."""
    p = Path(path)
    if not p.is_file():
        raise InputError(str(p), "PFM file not found")
    data = p.read_bytes()
    # three whitespace-separated header tokens, then exactly one whitespace byte before the raster
    m = re.match(rb"(P[Ff])\s+(\d+)\s+(\d+)\s+([-+0-9.eE]+)\s", data)
    if not m:
        raise InputError(str(p), "not a PFM file (bad header)")
    kind, w, h, scale = m.group(1), int(m.group(2)), int(m.group(3)), float(m.group(4))
    ch = 3 if kind == b"PF" else 1
    if scale == 0 or w <= 0 or h <= 0:
        raise InputError(str(p), "bad PFM header (zero size or scale)")
    dtype = "<f4" if scale < 0 else ">f4"
    n = w * h * ch
    body = data[m.end():]
    if len(body) < 4 * n:
        raise InputError(str(p), f"PFM file is truncated ({len(body)} of {4 * n} raster bytes)")
    a = np.frombuffer(body[: 4 * n], dtype=dtype).astype(np.float32)
    a = a.reshape(h, w, ch) if ch == 3 else a.reshape(h, w)
    return np.ascontiguousarray(a[::-1])


def write_pfm(path: str | os.PathLike, arr: np.ndarray) -> Path:
    """Write (H, W) or (H, W, 3) floats as little-endian PFM (scale −1), NaN → ``inf``, atomically."""
    a = np.asarray(arr, dtype=np.float32)
    if a.ndim == 3 and a.shape[2] == 3:
        kind = b"PF"
    elif a.ndim == 2:
        kind = b"Pf"
    else:
        raise InputError(str(path), f"PFM holds (H, W) or (H, W, 3) arrays, got shape {a.shape}")
    a = np.where(np.isnan(a), np.float32(np.inf), a)
    h, w = a.shape[:2]
    header = kind + b"\n%d %d\n-1.0\n" % (w, h)
    raster = np.ascontiguousarray(a[::-1]).astype("<f4").tobytes()
    with atomic_path(path) as tmp:
        tmp.write_bytes(header + raster)
    return Path(path)
