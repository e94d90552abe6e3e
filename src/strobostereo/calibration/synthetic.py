"""Synthetic board views with a known camera pair, for tests and benchmarks.

Two levels:

* :func:`synthetic_detections` — exact corner projections (``cv2.projectPoints``, full Brown
  model) plus Gaussian noise: for checking the solver and its standard errors (Monte Carlo);
* :func:`render_view` — a board image (chessboard, ChArUco, circle grids) warped by the exact
  homography of a distortion-free camera, rendered at 4× and area-averaged (a box-filtered
  pixel), with optional blur and noise: for checking detection + calibration end to end.
"""

from __future__ import annotations

import cv2
import numpy as np

from strobostereo.calibration.stereo import ViewDetection
from strobostereo.calibration.targets import Board, Detection
from strobostereo.core.camera import CameraModel

_SS = 4  # supersampling factor of the renderer


def default_rig(image_size=(640, 480), f_px=800.0, baseline_mm=100.0, toe_deg=8.0, dist=None):
    """A toed-in stereo pair: (left CameraModel, right CameraModel, R, T) with X_r = R·X_l + T."""
    w, h = image_size
    d = np.zeros(5) if dist is None else np.asarray(dist, float)
    left = CameraModel(np.array([[f_px, 0, w / 2 - 3.2], [0, f_px * 1.001, h / 2 + 2.1], [0, 0, 1]]), d, image_size)
    right = CameraModel(np.array([[f_px * 1.01, 0, w / 2 + 4.5], [0, f_px * 1.011, h / 2 - 1.7], [0, 0, 1]]),
                        d * 0.9, image_size)
    R = cv2.Rodrigues(np.radians([0.3, -toe_deg, 0.2]))[0]
    C = np.array([baseline_mm, 0.0, 0.0])  # right centre in the left frame
    T = -R @ C
    return left, right, R, T


def board_poses(board: Board, n: int, rng: np.random.Generator, distance_mm: float = 450.0,
                max_tilt_deg: float = 35.0, centre_x_mm: float = 50.0):
    """``n`` random board poses (rvec, tvec), board → left camera, centred between the cameras."""
    obj = board.object_points()
    mid = 0.5 * (obj.min(0) + obj.max(0))
    poses = []
    for _ in range(n):
        ang = np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
        rz = np.radians(rng.uniform(-20, 20))
        Rb = cv2.Rodrigues(np.array([ang[0], ang[1], 0.0]))[0] @ cv2.Rodrigues(np.array([0, 0, rz]))[0]
        c = np.array([centre_x_mm + rng.uniform(-60, 60), rng.uniform(-40, 40), distance_mm * rng.uniform(0.85, 1.15)])
        tvec = c - Rb @ mid
        poses.append((cv2.Rodrigues(Rb)[0].ravel(), tvec))
    return poses


def _right_pose(rvec, tvec, R, T):
    Rb = cv2.Rodrigues(np.asarray(rvec, float))[0]
    return cv2.Rodrigues(R @ Rb)[0].ravel(), R @ np.asarray(tvec, float) + T


def _inside(uv, size, margin=5):
    w, h = size
    return bool(np.all((uv[:, 0] > margin) & (uv[:, 0] < w - margin) & (uv[:, 1] > margin) & (uv[:, 1] < h - margin)))


def synthetic_detections(board: Board, left: CameraModel, right: CameraModel, R, T, poses,
                         noise_px: float = 0.0, rng: np.random.Generator | None = None) -> list[ViewDetection]:
    """Exact projections of every board point in both cameras, plus N(0, noise_px²) per coordinate."""
    rng = rng or np.random.default_rng(0)
    obj = board.object_points()
    ids = np.arange(len(obj))
    out = []
    for i, (rv, tv) in enumerate(poses):
        ul = left.project(obj, rv, tv)
        ur = right.project(obj, *_right_pose(rv, tv, R, T))
        ul = ul + rng.normal(0, noise_px, ul.shape)
        ur = ur + rng.normal(0, noise_px, ur.shape)
        out.append(ViewDetection(f"{i:02d}", Detection(ids, ul, "synthetic"), Detection(ids, ur, "synthetic")))
    return out


def visible_poses(board: Board, left, right, R, T, n: int, rng, **kw):
    """Random poses whose board points all fall inside both images."""
    obj = board.object_points()
    out = []
    for _ in range(200 * n):
        (rv, tv), = board_poses(board, 1, rng, **kw)
        if _inside(left.project(obj, rv, tv), left.image_size, 25) and \
           _inside(right.project(obj, *_right_pose(rv, tv, R, T)), right.image_size, 25):
            out.append((rv, tv))
            if len(out) == n:
                return out
    raise RuntimeError("could not place the board inside both images")


# --- image rendering ----------------------------------------------------------------------
def board_canvas(board: Board, px_per_square: int = 120):
    """A board image and the 3×3 matrix mapping board mm (x, y, 1) to its pixel centres."""
    s = board.square_mm
    ppm = px_per_square / s
    if board.kind == "charuco":
        b = board.charuco_board()
        nx, ny = board.cols + 1, board.rows + 1
        m = px_per_square // 2
        img = b.generateImage((nx * px_per_square + 2 * m, ny * px_per_square + 2 * m), marginSize=m, borderBits=1)
        # generateImage fills pixel index ranges; their edges lie at index − 0.5 in centre coords.
        A = np.array([[ppm, 0, m - 0.5], [0, ppm, m - 0.5], [0, 0, 1]])
        return img, A
    if board.kind == "chessboard":
        nx, ny = board.cols + 1, board.rows + 1
        m = px_per_square
        img = np.full((ny * px_per_square + 2 * m, nx * px_per_square + 2 * m), 255, np.uint8)
        for j in range(ny):
            for i in range(nx):
                if (i + j) % 2 == 0:
                    img[m + j * px_per_square:m + (j + 1) * px_per_square, m + i * px_per_square:m + (i + 1) * px_per_square] = 0
        # inner corner (0, 0) is one square in from the board's outer corner
        A = np.array([[ppm, 0, m + px_per_square - 0.5], [0, ppm, m + px_per_square - 0.5], [0, 0, 1]])
        return img, A
    obj = board.object_points()
    m = 2 * px_per_square
    wmm, hmm = obj[:, 0].max(), obj[:, 1].max()
    W, H = int(wmm * ppm) + 2 * m, int(hmm * ppm) + 2 * m
    img = np.full((H, W), 255, np.uint8)
    A = np.array([[ppm, 0, m], [0, ppm, m], [0, 0, 1.0]])
    shift = 4  # sub-pixel circle centres via cv2's fixed-point 'shift'
    rad = (0.3 if board.kind == "circles" else 0.35) * px_per_square
    for x, y, _ in obj:
        cx, cy = A[0, 0] * x + A[0, 2], A[1, 1] * y + A[1, 2]
        cv2.circle(img, (int(round(cx * 16)), int(round(cy * 16))), int(round(rad * 16)), 0, -1, cv2.LINE_AA, shift)
    return img, A


def render_view(board: Board, cam: CameraModel, rvec, tvec, blur_sigma_px: float = 0.6, noise_grey: float = 1.5,
                rng: np.random.Generator | None = None, background: int = 140) -> np.ndarray:
    """Render ``board`` seen by a distortion-free ``cam`` at pose (rvec, tvec) as uint8 greyscale."""
    rng = rng or np.random.default_rng(0)
    canvas, A = board_canvas(board)
    Rb = cv2.Rodrigues(np.asarray(rvec, float))[0]
    Hb = cam.camera_matrix @ np.column_stack([Rb[:, 0], Rb[:, 1], np.asarray(tvec, float)])  # board mm → px
    # Output pixel centre x maps to 4x + 1.5 at 4× (INTER_AREA averages 4×4 blocks).
    S = np.array([[_SS, 0, (_SS - 1) / 2], [0, _SS, (_SS - 1) / 2], [0, 0, 1]])
    H = S @ Hb @ np.linalg.inv(A)
    w, h = cam.image_size
    hi = cv2.warpPerspective(canvas, H, (w * _SS, h * _SS), flags=cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=background)
    img = cv2.resize(hi, (w, h), interpolation=cv2.INTER_AREA).astype(np.float64)
    img = 30 + img * (200 / 255)  # finite contrast, like a real exposure
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
    img += rng.normal(0, noise_grey, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def render_stereo_views(board: Board, left, right, R, T, poses, **kw):
    """Left/right images for each pose (board → left camera)."""
    out = []
    for rv, tv in poses:
        out.append((render_view(board, left, rv, tv, **kw), render_view(board, right, *_right_pose(rv, tv, R, T), **kw)))
    return out


def true_corners(board: Board, cam: CameraModel, rvec, tvec) -> np.ndarray:
    return cam.project(board.object_points(), rvec, tvec)
