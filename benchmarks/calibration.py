"""Benchmark: whole calibration job (detection + solve) against a plain cv2 script, same images.

    python benchmarks/calibration.py [--repeats 3]

Peers, each timed side by side with ours in one run (interleaved, best of N):

* ``cv2 classic`` — what OpenCV's stereo_calib sample does: findChessboardCorners + cornerSubPix
  (11×11 half-window), calibrateCamera × 2, stereoCalibrate(USE_INTRINSIC_GUESS). Same detector
  family as our default.
* ``cv2 SB`` — the same with findChessboardCornersSB(CALIB_CB_ACCURACY) as the detector.

Ours (``strobostereo``) = pair + read + detect + per-camera + joint solve + outlier check +
Jacobian standard errors + rectification epipolar check (no report). Data: OpenCV's 13 pairs
(vendored) and DICe's 21 simulated pairs (../shared/data, skipped when absent).
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from strobostereo.calibration import Board, calibrate_folder  # noqa: E402

CRIT = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-6)


def plain_cv2(lefts, rights, pattern, square, detector):
    """A plain OpenCV script, as a user would write it from the samples."""
    objp = np.zeros((pattern[0] * pattern[1], 3), np.float32)
    objp[:, :2] = np.mgrid[0:pattern[0], 0:pattern[1]].T.reshape(-1, 2) * square
    obj, pl, pr, size = [], [], [], None
    for a, b in zip(lefts, rights):
        pts = []
        for f in (a, b):
            img = cv2.imread(f, cv2.IMREAD_GRAYSCALE)
            size = img.shape[::-1]
            if detector == "sb":
                ok, c = cv2.findChessboardCornersSB(img, pattern, flags=cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE)
            else:
                ok, c = cv2.findChessboardCorners(img, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
                if ok:
                    c = cv2.cornerSubPix(img, c, (11, 11), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01))
            pts.append(c if ok else None)
        if pts[0] is not None and pts[1] is not None:
            obj.append(objp)
            pl.append(pts[0])
            pr.append(pts[1])
    _, K1, D1, _, _ = cv2.calibrateCamera(obj, pl, size, None, None)
    _, K2, D2, _, _ = cv2.calibrateCamera(obj, pr, size, None, None)
    rms, *_ = cv2.stereoCalibrate(obj, pl, pr, K1, D1, K2, D2, size, flags=cv2.CALIB_USE_INTRINSIC_GUESS, criteria=CRIT)
    return rms


def ours(folder, board):
    return calibrate_folder(folder, board).calibration.rms_px


def timed(fn, *a):
    t = time.perf_counter()
    r = fn(*a)
    return time.perf_counter() - t, r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sb-dice", action="store_true", help="also time the SB peer on DICe (about 1–3 min a run here)")
    args = ap.parse_args()
    sets = [("OpenCV 13 pairs", REPO / "tests/data/opencv_stereo_calib", "left*.jpg", "right*.jpg", Board("chessboard", 9, 6, 25.0))]
    data = Path(os.environ.get("STROBOSTEREO_DATA", REPO.parent / "shared" / "data"))
    if (data / "dice_sim_checkerboard").is_dir():
        sets.append(("DICe 21 pairs", data / "dice_sim_checkerboard", "*_0.jpeg", "*_1.jpeg", Board("chessboard", 12, 8, 5.0)))
    else:
        print(f"(DICe set not found under {data}: skipped)")
    rows = []
    for name, folder, lg, rg, board in sets:
        lefts, rights = sorted(glob.glob(str(folder / lg))), sorted(glob.glob(str(folder / rg)))
        runs = [("ours", ours, (folder, board)),
                ("cv2 classic", plain_cv2, (lefts, rights, board.pattern_size, board.square_mm, "classic"))]
        if "DICe" not in name or args.sb_dice:
            runs.append(("cv2 SB", plain_cv2, (lefts, rights, board.pattern_size, board.square_mm, "sb")))
        best = {k: (np.inf, None) for k, _, _ in runs}
        for rep in range(args.repeats):
            for key, fn, fa in runs:
                if key == "cv2 SB" and "DICe" in name and rep > 0:
                    continue  # one SB run on DICe is enough (about a minute)
                t, rms = timed(fn, *fa)
                if t < best[key][0]:
                    best[key] = (t, rms)
        t0, r0 = best["ours"]
        for key in [k for k in best if k != "ours"]:
            t1, r1 = best[key]
            rows.append((name, key, t0, t1, t0 / t1, r0, r1))
    print(f"{'data':16s} {'peer':12s} {'ours s':>8s} {'peer s':>8s} {'ratio':>6s} {'ours RMS px':>12s} {'peer RMS px':>12s}")
    for r in rows:
        print(f"{r[0]:16s} {r[1]:12s} {r[2]:8.3f} {r[3]:8.3f} {r[4]:6.2f} {r[5]:12.4f} {r[6]:12.4f}")
    print(f"(best of {args.repeats} interleaved runs; OpenCV {cv2.__version__}; ratio = ours / peer, goal ≤ 1.2)")


if __name__ == "__main__":
    main()
