"""Reader for VIC-3D project files' stereo calibration (``cal.xml`` / ``.z3d`` XML), as used by DICe.

Format (DICe ``src/core/DICe_CameraSystem.cpp``, which reads these files)::

    <camera id="i">cx cy fx fy fs k1 k2 k3<orientation>α β γ tx ty tz</orientation></camera>

fs is the skew (px), α, β, γ Cardan–Bryant angles (degrees) with R = Rz(γ)·Ry(β)·Rx(α), and
(R, t) maps world → camera i (mm). The image size comes from the ``polygonmask`` width/height.

Distortion: VIC-3D's radial terms are taken as the Brown/OpenCV radial model (k1 r² + k2 r⁴ +
k3 r⁶). This is an assumption — DICe's own reader marks the VIC-3D model as unconfirmed — and it
only matters away from the image centre; frame-to-frame comparisons (noise floors) cancel it.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from strobostereo.core.camera import CameraModel, StereoCalibration
from strobostereo.core.errors import InputError

_CAM = re.compile(r'<camera\s+id="(\d+)"\s*>([^<]*)<orientation>([^<]*)</orientation>', re.S)
_MASK = re.compile(r'<polygonmask\s+width="(\d+)"\s+height="(\d+)"')


def cardan_rotation(alpha_deg: float, beta_deg: float, gamma_deg: float) -> np.ndarray:
    """R = Rz(γ)·Ry(β)·Rx(α) (angles in degrees), the VIC-3D/DICe convention."""
    a, b, g = (math.radians(v) for v in (alpha_deg, beta_deg, gamma_deg))
    ca, sa, cb, sb, cg, sg = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(g), math.sin(g)
    return np.array([
        [cb * cg, sa * sb * cg - ca * sg, ca * sb * cg + sa * sg],
        [cb * sg, sa * sb * sg + ca * cg, ca * sb * sg - sa * cg],
        [-sb, sa * cb, ca * cb],
    ])


def read_vic3d_calibration(path, left_camera: int = 0, image_size: tuple[int, int] | None = None) -> StereoCalibration:
    """A :class:`StereoCalibration` from a VIC-3D project file; ``left_camera`` picks the reference view.

    X_right = R·X_left + T with R = R_r·R_lᵀ and T = t_r − R·t_l (both world → camera).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(str(p), "VIC-3D calibration file not found")
    text = p.read_text(encoding="latin-1")
    cams = {}
    for m in _CAM.finditer(text):
        intr = [float(v) for v in m.group(2).split()]
        ori = [float(v) for v in m.group(3).split()]
        if len(intr) != 8 or len(ori) != 6:
            raise InputError(str(p), f"camera {m.group(1)}: expected 8 intrinsics and 6 orientation values")
        cams[int(m.group(1))] = (intr, ori)
    if sorted(cams) != [0, 1]:
        raise InputError(str(p), f"expected cameras 0 and 1, found {sorted(cams)}")
    if image_size is None:
        mm = _MASK.search(text)
        if not mm:
            raise InputError(str(p), "no image size (polygonmask width/height); pass image_size")
        image_size = (int(mm.group(1)), int(mm.group(2)))
    if left_camera not in (0, 1):
        raise InputError("left_camera", f"must be 0 or 1, got {left_camera}")

    def model(i):
        (cx, cy, fx, fy, fs, k1, k2, k3), ori = cams[i]
        K = np.array([[fx, fs, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return CameraModel(K, np.array([k1, k2, 0.0, 0.0, k3]), image_size), cardan_rotation(*ori[:3]), np.array(ori[3:])

    (cl, Rl, tl), (cr, Rr, tr) = model(left_camera), model(1 - left_camera)
    R = Rr @ Rl.T
    T = tr - R @ tl
    return StereoCalibration(cl, cr, R, T, meta={"source": str(p), "format": "VIC-3D", "left_camera": left_camera})
