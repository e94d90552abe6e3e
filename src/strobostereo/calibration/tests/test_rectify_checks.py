"""Undistortion and rectification checks on rendered / projected data."""

import numpy as np
import pytest

from strobostereo.calibration import Board, rectify_points, rectify_stereo, undistort
from strobostereo.calibration.synthetic import default_rig, render_view, true_corners, visible_poses
from strobostereo.calibration.targets import detect_board
from strobostereo.core.camera import CameraModel, StereoCalibration
from strobostereo.core.errors import InputError


def test_undistort_straightens_a_distorted_board():
    board = Board("chessboard", 9, 6, 20.0)
    ideal, right, R, T = default_rig()
    rng = np.random.default_rng(12)
    (rv, tv), = visible_poses(board, ideal, right, R, T, 1, rng)
    img = render_view(board, ideal, rv, tv, rng=rng, noise_grey=0.5)
    # Distort the ideal image with a known Brown model: the camera 'cam' sees img through it.
    cam = CameraModel(ideal.camera_matrix, np.array([-0.2, 0.08, 0.0, 0.0, 0.0]), ideal.image_size)
    import cv2

    # map for distorted pixel -> ideal pixel: undistortPoints of every distorted pixel
    w, h = ideal.image_size
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    und = cv2.undistortPoints(np.stack([xs.ravel(), ys.ravel()], 1).reshape(-1, 1, 2), cam.camera_matrix,
                              cam.dist_coeffs, P=ideal.camera_matrix).reshape(h, w, 2)
    distorted = cv2.remap(img.astype(np.float32), und[..., 0].astype(np.float32), und[..., 1].astype(np.float32),
                          cv2.INTER_CUBIC)
    out, K_new = undistort(np.clip(distorted, 0, 255).astype(np.uint8), cam, alpha=0.0)
    d = detect_board(np.nan_to_num(np.clip(out, 0, 255), nan=128).astype(np.uint8), board)
    assert d is not None
    # the undistorted corners are the pinhole projections through K_new
    truth = CameraModel(K_new, np.zeros(5), ideal.image_size).project(board.object_points(), rv, tv)
    assert np.sqrt(np.mean(np.sum((d.corners_px - truth) ** 2, axis=1))) < 0.15
    with pytest.raises(InputError, match="image"):
        undistort(np.zeros((10, 10)), cam)


def test_rectified_corners_share_rows():
    board = Board("chessboard", 9, 6, 20.0)
    left, right, R, T = default_rig(dist=[-0.1, 0.03, 0, 0, 0])
    rng = np.random.default_rng(13)
    (rv, tv), = visible_poses(board, left, right, R, T, 1, rng)
    calib = StereoCalibration(left=left, right=right, R=R, T=T)
    rect = rectify_stereo(calib)
    from strobostereo.calibration.synthetic import _right_pose

    a = rectify_points(true_corners(board, left, rv, tv), calib, rect, "left")
    b = rectify_points(true_corners(board, right, *_right_pose(rv, tv, R, T)), calib, rect, "right")
    assert np.abs(a[:, 1] - b[:, 1]).max() < 1e-3
    assert not rect.vertical
