"""Calibration targets and their detection in one image.

Supported boards (``Board.kind``):

* ``"chessboard"`` — the classic ``findChessboardCorners`` + ``cornerSubPix`` (Förstner-type
  gradient refinement), with ``cv2.findChessboardCornersSB`` + ``CALIB_CB_ACCURACY`` (Duda &
  Frese, BMVC 2018) as the fallback, or the other way round (``detector="sb"``);
* ``"charuco"`` — OpenCV 5 ``aruco.CharucoDetector``; partial views are allowed, each corner
  keeps its board id so a stereo view uses only the corners seen by both cameras;
* ``"circles"`` / ``"acircles"`` — symmetric / asymmetric circle grids (``findCirclesGrid``).

``cols`` × ``rows`` always count *inner* corners (chessboard, ChArUco) or circles per row ×
rows (grids), as in OpenCV's ``patternSize``. Board points lie in the board plane z = 0, in mm.
This module is kept light (cv2 + numpy only) because detection runs in worker processes.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from strobostereo.core.errors import InputError

BOARD_KINDS = ("chessboard", "charuco", "circles", "acircles")
DETECTORS = ("sb", "classic")

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 0.001)


@dataclass(frozen=True)
class Board:
    """A planar calibration target.

    Parameters
    ----------
    kind : {"chessboard", "charuco", "circles", "acircles"}
    cols, rows : int
        Inner corners (chessboard, ChArUco) or circles per row / number of rows (grids).
    square_mm : float
        Square side (chessboard, ChArUco), circle pitch (symmetric grid) or half the diagonal
        pitch (asymmetric grid, OpenCV's convention).
    marker_mm : float, optional
        ChArUco marker side; default 0.7 × ``square_mm``.
    dictionary : str
        ChArUco ArUco dictionary name (``cv2.aruco.DICT_*``).
    legacy : bool
        ChArUco pattern of OpenCV < 4.6 (and calib.io) for even row counts.
    """

    kind: str = "chessboard"
    cols: int = 9
    rows: int = 6
    square_mm: float = 25.0
    marker_mm: float | None = None
    dictionary: str = "DICT_5X5_100"
    legacy: bool = False

    def __post_init__(self):
        if self.kind not in BOARD_KINDS:
            raise InputError("--board", f"unknown board '{self.kind}' (use one of {', '.join(BOARD_KINDS)})")
        if int(self.cols) < 2 or int(self.rows) < 2:
            raise InputError("--cols/--rows", f"need at least 2×2 points, got {self.cols}×{self.rows}")
        if not (np.isfinite(self.square_mm) and self.square_mm > 0):
            raise InputError("--square-mm", f"must be a positive length, got {self.square_mm}")
        if self.kind == "charuco":
            m = self.marker_mm if self.marker_mm is not None else 0.7 * self.square_mm
            if not (0 < m < self.square_mm):
                raise InputError("--marker-mm", f"must lie between 0 and the square side {self.square_mm}, got {m}")
            if not hasattr(cv2.aruco, self.dictionary):
                raise InputError("--dictionary", f"unknown ArUco dictionary '{self.dictionary}'")

    @property
    def pattern_size(self) -> tuple[int, int]:
        return int(self.cols), int(self.rows)

    @property
    def n_points(self) -> int:
        return int(self.cols) * int(self.rows)

    def object_points(self) -> np.ndarray:
        """(N, 3) board points in mm, indexed by point id (row-major, OpenCV order)."""
        c, r = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        c, r = c.ravel().astype(float), r.ravel().astype(float)
        if self.kind == "acircles":
            x = (2 * c + r % 2) * self.square_mm
        else:
            x = c * self.square_mm
        if self.kind == "charuco":
            # CharucoBoard corner ids are row-major over inner corners, origin at the first one
            # offset by one square from the board's outer corner.
            return self.charuco_board().getChessboardCorners().astype(np.float64).reshape(-1, 3)
        return np.column_stack([x, r * self.square_mm, np.zeros_like(x)])

    def charuco_board(self):
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        m = self.marker_mm if self.marker_mm is not None else 0.7 * self.square_mm
        b = cv2.aruco.CharucoBoard((int(self.cols) + 1, int(self.rows) + 1), float(self.square_mm), float(m), d)
        if self.legacy:
            b.setLegacyPattern(True)
        return b

    def describe(self) -> str:
        return f"{self.kind} {self.cols}×{self.rows}, {self.square_mm:g} mm"


@dataclass(frozen=True)
class Detection:
    """Board points found in one image: ``ids`` index :meth:`Board.object_points`."""

    ids: np.ndarray       # (n,) int
    corners_px: np.ndarray  # (n, 2) float64
    method: str


def detect_board(img: np.ndarray, board: Board, detector: str = "classic") -> Detection | None:
    """Find ``board`` in a greyscale image; return ``None`` when it is not found.

    ``detector`` applies to chessboards. ``"classic"`` (default): ``findChessboardCorners`` +
    ``cornerSubPix``, falling back to ``findChessboardCornersSB(CALIB_CB_ACCURACY)`` when the
    classic detector misses the board. ``"sb"``: the same two, in the other order.

    Why classic first (measured, docs/calibration.md): on OpenCV's 13 pairs it gives 0.215 px
    stereo RMS against 0.271 px with SB; on DICe's simulated 1920×1200 set 0.022 against
    0.087 px, and SB took 57 s for the 42 images against 0.7 s.
    """
    if detector not in DETECTORS:
        raise InputError("--detector", f"unknown detector '{detector}' (use sb or classic)")
    img = _to_gray8(img)
    if board.kind == "chessboard":
        return _detect_chessboard(img, board, detector)
    if board.kind == "charuco":
        return _detect_charuco(img, board)
    return _detect_circles(img, board)


def is_point_symmetric(board: Board) -> bool:
    """True when relabelling the points in reverse order (a 180° turn) gives the same geometry.

    Then a detector's ordering is ambiguous (``findChessboardCornersSB`` picks either order at
    random on 12×8 boards); ChArUco ids and the asymmetric grid are unambiguous.
    """
    return board.kind in ("chessboard", "circles")


def row_direction(corners_px: np.ndarray, board: Board) -> np.ndarray:
    """Image direction of the board's first row (point 0 → point cols−1)."""
    p = np.asarray(corners_px).reshape(-1, 2)
    return p[board.cols - 1] - p[0]


def canonical_order(corners_px: np.ndarray, board: Board) -> np.ndarray:
    """Put a full-grid point list in a repeatable order: right-handed, first row pointing right.

    Right-handed: seen from the front, row direction × column direction points into the board
    (positive z-cross in image coordinates, y down), as for the board's own x, y axes.

    This makes the labelling repeatable; :func:`~strobostereo.calibration.stereo.build_views`
    also matches the right camera's order to the left one's within each view.
    """
    if not is_point_symmetric(board):
        return corners_px
    g = np.asarray(corners_px).reshape(board.rows, board.cols, 2)
    u, v = g[0, -1] - g[0, 0], g[-1, 0] - g[0, 0]
    if u[0] * v[1] - u[1] * v[0] < 0:
        # Mirrored labelling (rows run against the board's handedness; findCirclesGrid with
        # CALIB_CB_CLUSTERING does this): no board pose can produce it, so reverse each row.
        g = g[:, ::-1]
    p = np.ascontiguousarray(g.reshape(-1, 2))
    if row_direction(p, board)[0] < 0:
        return np.ascontiguousarray(p[::-1])
    return p


def _to_gray8(img: np.ndarray) -> np.ndarray:
    img = np.asarray(img)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        # 12/16-bit sensors: scale to 8 bit for the detectors (they require CV_8U).
        hi = float(img.max()) or 1.0
        img = np.clip(img.astype(np.float64) * (255.0 / hi), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


def _detect_chessboard(img, board, detector):
    if detector == "sb":
        d = _chessboard_sb(img, board)
        return d if d is not None else _chessboard_classic(img, board)
    d = _chessboard_classic(img, board)
    return d if d is not None else _chessboard_sb(img, board)


def _chessboard_sb(img, board):
    ok, c = cv2.findChessboardCornersSB(img, board.pattern_size,
                                        flags=cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok or c is None or len(c) != board.n_points:
        return None
    return Detection(np.arange(board.n_points), canonical_order(c.reshape(-1, 2).astype(np.float64), board), "sb")


def _chessboard_classic(img, board):
    ok, c = cv2.findChessboardCorners(img, board.pattern_size,
                                      flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok or c is None or len(c) != board.n_points:
        return None
    # cornerSubPix half-window = a fifth of the square (clear of the neighbouring corners and of
    # the board edge: a quarter pulled an edge corner of right02.jpg 3 px off),
    # at most 11 (OpenCV's samples use 11 whatever the square size, which costs accuracy on
    # small squares: 0.277 against 0.215 px stereo RMS on OpenCV's 13 pairs).
    grid = c.reshape(board.rows, board.cols, 2)
    sq = float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=2)))
    half = int(np.clip(sq / 5, 2, 11))
    c = cv2.cornerSubPix(img, c.astype(np.float32), (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return Detection(np.arange(board.n_points), canonical_order(c.reshape(-1, 2).astype(np.float64), board), "classic")


def _detect_charuco(img, board):
    det = cv2.aruco.CharucoDetector(board.charuco_board())
    ch_corners, ch_ids, _, _ = det.detectBoard(img)
    if ch_ids is None or len(ch_ids) < 4:
        return None
    ids = ch_ids.ravel().astype(int)
    order = np.argsort(ids)
    return Detection(ids[order], ch_corners.reshape(-1, 2).astype(np.float64)[order], "charuco")


def _detect_circles(img, board):
    flag = cv2.CALIB_CB_SYMMETRIC_GRID if board.kind == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
    params = cv2.SimpleBlobDetector_Params()
    params.maxArea = float(img.size) / 4  # large circles in close-up metrology views
    params.minArea = 10.0
    blob = cv2.SimpleBlobDetector_create(params)
    # Dark circles on white, or the inverse; then CALIB_CB_CLUSTERING, which copes with strong
    # perspective that defeats the default grid finder (seen on 35° board tilts).
    for candidate, extra in ((img, 0), (255 - img, 0), (img, cv2.CALIB_CB_CLUSTERING), (255 - img, cv2.CALIB_CB_CLUSTERING)):
        ok, c = cv2.findCirclesGrid(candidate, board.pattern_size, flags=flag | extra, blobDetector=blob)
        if ok and c is not None and len(c) == board.n_points:
            return Detection(np.arange(board.n_points), canonical_order(c.reshape(-1, 2).astype(np.float64), board),
                             board.kind)
    return None
