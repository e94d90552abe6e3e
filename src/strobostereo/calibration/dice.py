"""Reader for DICe camera-system XML files (``system_type_3D = OPENCV``).

Used to compare with DICe's reference calibrations (dicengine/dice, BSD-3-Clause). Format (DICe
``src/core/DICe_CameraSystem.cpp``): per ``CAMERA i`` list CX, CY, FX, FY, K1, K2, K3 (OpenCV
radial) and, for camera 1, TX, TY, TZ (mm) and ALPHA, BETA, GAMMA (degrees).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from strobostereo.core.errors import InputError


def read_dice_camera_system(path) -> dict:
    """Return ``{"cameras": [{"fx", "fy", "cx", "cy", "k1", "k2", "k3", ...}, ...]}`` (floats)."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except (ET.ParseError, OSError) as e:
        raise InputError(str(p), f"not a readable DICe XML file ({e})") from None
    cams = []
    for plist in root.iter("ParameterList"):
        name = plist.get("name", "")
        if not name.upper().startswith("CAMERA"):
            continue
        cam = {}
        for par in plist.findall("Parameter"):
            if par.get("type") == "double":
                cam[par.get("name").lower()] = float(par.get("value"))
        cams.append(cam)
    if len(cams) < 2:
        raise InputError(str(p), f"expected two CAMERA lists, found {len(cams)}")
    return {"cameras": cams}


def dice_camera_matrix(cam: dict) -> np.ndarray:
    return np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1.0]])


def dice_rotation(cam: dict) -> np.ndarray:
    """Rotation of camera 1 relative to camera 0 from ALPHA, BETA, GAMMA (degrees).

    Taken as ``R = Rz(γ)·Ry(β)·Rx(α)`` (X_1 = R·X_0 + T). This order is an assumption: on
    DICe's simulated set it agrees with our solution to 0.016°, while ``Rx·Ry·Rz`` is 0.11° off.
    """
    a, b, g = np.radians([cam.get("alpha", 0.0), cam.get("beta", 0.0), cam.get("gamma", 0.0)])
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(g), -np.sin(g), 0], [np.sin(g), np.cos(g), 0], [0, 0, 1]])
    return rz @ ry @ rx
