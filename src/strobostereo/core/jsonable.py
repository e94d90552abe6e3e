"""Convert numpy-laden results to plain JSON values (non-finite floats become ``null``)."""

from __future__ import annotations

import math

import numpy as np


def to_jsonable(o):
    """Recursively turn dicts/lists/tuples/ndarrays/numpy scalars into JSON-safe Python values.

    NaN and ±inf become ``None`` so the file stays strict JSON (``allow_nan=False``).
    """
    if isinstance(o, dict):
        return {str(k): to_jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [to_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return to_jsonable(o.tolist())
    if isinstance(o, (float, np.floating)):
        return None if not math.isfinite(float(o)) else float(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o
