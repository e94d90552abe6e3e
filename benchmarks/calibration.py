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


def plain_cv2_per_view(lefts, rights, pattern, square):
    """The classic peer again, with stereoCalibrateExtended for its per-view errors."""
    objp = np.zeros((pattern[0] * pattern[1], 3), np.float32)
    objp[:, :2] = np.mgrid[0:pattern[0], 0:pattern[1]].T.reshape(-1, 2) * square
    obj, pl, pr = [], [], []
    for a, b in zip(lefts, rights):
        pts = []
        for f in (a, b):
            img = cv2.imread(f, cv2.IMREAD_GRAYSCALE)
            size = img.shape[::-1]
            ok, c = cv2.findChessboardCorners(img, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
            c = cv2.cornerSubPix(img, c, (11, 11), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01))
            pts.append(c)
        obj.append(objp)
        pl.append(pts[0])
        pr.append(pts[1])
    _, K1, D1, _, _ = cv2.calibrateCamera(obj, pl, size, None, None)
    _, K2, D2, _, _ = cv2.calibrateCamera(obj, pr, size, None, None)
    out = cv2.stereoCalibrateExtended(obj, pl, pr, K1, D1, K2, D2, size, None, None,
                                      flags=cv2.CALIB_USE_INTRINSIC_GUESS, criteria=CRIT)
    return out[0], out[-1]


def accuracy():
    """Per-view table (ours vs the classic cv2 peer), DICe vs its gold file, Monte-Carlo sigmas."""
    from strobostereo.calibration.dice import read_dice_camera_system
    from strobostereo.calibration.stereo import build_views, joint_standard_errors, parse_flags, solve_stereo
    from strobostereo.calibration.synthetic import default_rig, synthetic_detections, visible_poses

    folder = REPO / "tests/data/opencv_stereo_calib"
    lefts, rights = sorted(glob.glob(str(folder / "left*.jpg"))), sorted(glob.glob(str(folder / "right*.jpg")))
    res = calibrate_folder(folder, Board("chessboard", 9, 6, 25.0))
    c = res.calibration
    prms, pview = plain_cv2_per_view(lefts, rights, (9, 6), 25.0)
    print("\n## OpenCV 13 pairs: per-view RMS (px)")
    print(f"{'view':6s} {'ours L':>8s} {'ours R':>8s} {'cv2 L':>8s} {'cv2 R':>8s}")
    for n, (l, r), (pl, pr) in zip(c.views_used, c.per_view_rms_px, pview):
        print(f"{n:6s} {l:8.4f} {r:8.4f} {pl:8.4f} {pr:8.4f}")
    print(f"{'all':6s} {c.rms_px:17.4f} {prms:17.4f}   (stereo RMS: ours / cv2.stereoCalibrate)")
    print(f"rejected: {c.views_rejected}; epipolar mean/max {res.epipolar['mean_px']:.4f}/{res.epipolar['max_px']:.4f} px")
    se = c.std_errors
    print(f"left fx {c.left.fx:.3f} ± {se['left']['fx']:.3f}, cx {c.left.cx:.3f} ± {se['left']['cx']:.3f}, "
          f"T = {np.round(c.T, 3)} ± {np.round(se['T_mm'], 3)} mm (25 mm squares assumed)")

    data = Path(os.environ.get("STROBOSTEREO_DATA", REPO.parent / "shared" / "data")) / "dice_sim_checkerboard"
    if data.is_dir():
        g = read_dice_camera_system(data / "sim_checkerboard_cal_gold.xml")["cameras"]
        c = calibrate_folder(data, Board("chessboard", 12, 8, 5.0)).calibration
        print("\n## DICe 21 simulated pairs against sim_checkerboard_cal_gold.xml")
        for side, cam, gc in (("cam0", c.left, g[0]), ("cam1", c.right, g[1])):
            print(f"{side}: fx {cam.fx:.2f} (gold {gc['fx']:.2f}, {100 * (cam.fx / gc['fx'] - 1):+.4f} %), "
                  f"fy {cam.fy:.2f} ({100 * (cam.fy / gc['fy'] - 1):+.4f} %), cx {cam.cx:.2f} (gold {gc['cx']:.2f}), "
                  f"cy {cam.cy:.2f} (gold {gc['cy']:.2f}), k = {np.round(cam.dist_coeffs, 4)}")
        Tg = np.array([g[1]["tx"], g[1]["ty"], g[1]["tz"]])
        print(f"T {np.round(c.T, 4)} mm, gold {Tg}, diff {np.round(c.T - Tg, 4)} ± {np.round(c.std_errors['T_mm'], 4)} mm")
        from strobostereo.calibration.dice import dice_rotation

        dR = np.degrees(np.linalg.norm(cv2.Rodrigues(dice_rotation(g[1]).T @ c.R)[0]))
        print(f"rvec {np.round(np.degrees(cv2.Rodrigues(c.R)[0].ravel()), 4)} deg, gold angles "
              f"({g[1]['alpha']:.4f}, {g[1]['beta']:.4f}, {g[1]['gamma']:.4f}) deg; rotation differs by {dR:.4f} deg "
              f"(gold as Rz·Ry·Rx); RMS {c.rms_px:.4f} px; rejected {c.views_rejected}")

    board = Board("chessboard", 9, 6, 20.0)
    left, right, R, T = default_rig(dist=[-0.12, 0.08, 0.0005, -0.0003, 0.0])
    rng = np.random.default_rng(11)
    poses = visible_poses(board, left, right, R, T, 8, rng)
    samples, sig = [], []
    for _ in range(100):
        views, _ = build_views(synthetic_detections(board, left, right, R, T, poses, 0.25, rng), board)
        cal, _ = solve_stereo(views, left.image_size)
        s = joint_standard_errors(views, cal, parse_flags()[1])
        samples.append([cal.left.fx, cal.left.cx, cal.right.cy, cal.left.dist_coeffs[0], *cal.T, *cv2.Rodrigues(cal.R)[0].ravel()])
        sig.append([s["left"]["fx"], s["left"]["cx"], s["right"]["cy"], s["left"]["dist_coeffs"][0], *s["T_mm"],
                    *np.radians(s["rvec_deg"])])
    names = ["fx_L", "cx_L", "cy_R", "k1_L", "Tx", "Ty", "Tz", "rx", "ry", "rz"]
    spread, rep = np.std(samples, axis=0, ddof=1), np.mean(sig, axis=0)
    print("\n## Monte Carlo (100 replicates, 0.25 px noise, 8 views): empirical spread / reported sigma")
    print("  ".join(f"{n} {a / b:.2f}" for n, a, b in zip(names, spread, rep)))


def timed(fn, *a):
    t, c = time.perf_counter(), time.process_time()
    r = fn(*a)
    return (time.perf_counter() - t, time.process_time() - c), r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sb-dice", action="store_true", help="also time the SB peer on DICe (about 1–3 min a run here)")
    ap.add_argument("--accuracy", action="store_true", help="print the accuracy tables instead of timing")
    args = ap.parse_args()
    if args.accuracy:
        return accuracy()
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
        wall = {k: [] for k, _, _ in runs}
        cpu = {k: [] for k, _, _ in runs}
        rms = {}
        for rep in range(args.repeats):
            order = runs if rep % 2 == 0 else runs[::-1]  # alternate the order: no position bias
            for key, fn, fa in order:
                if key == "cv2 SB" and "DICe" in name and rep > 0:
                    continue  # one SB run on DICe is enough (about a minute)
                (tw, tc), rms[key] = timed(fn, *fa)
                wall[key].append(tw)
                cpu[key].append(tc)
        for key in [k for k in runs_keys(runs) if k != "ours"]:
            w0, w1 = min(wall["ours"]), min(wall[key])
            c0, c1 = min(cpu["ours"]), min(cpu[key])
            rows.append((name, key, w0, w1, w0 / w1, c0, c1, c0 / c1, rms["ours"], rms[key]))
    print(f"{'data':16s} {'peer':12s} {'ours s':>7s} {'peer s':>7s} {'ratio':>6s} {'ours cpu':>8s} {'peer cpu':>8s} "
          f"{'ratio':>6s} {'ours RMS':>9s} {'peer RMS':>9s}")
    for r in rows:
        print(f"{r[0]:16s} {r[1]:12s} {r[2]:7.3f} {r[3]:7.3f} {r[4]:6.2f} {r[5]:8.3f} {r[6]:8.3f} {r[7]:6.2f} "
              f"{r[8]:9.4f} {r[9]:9.4f}")
    print(f"(best of {args.repeats} interleaved runs in alternating order, wall and process CPU seconds; RMS in px; OpenCV {cv2.__version__}; "
          "ratio = ours / peer, goal ≤ 1.2)")


def runs_keys(runs):
    return [k for k, _, _ in runs]


if __name__ == "__main__":
    main()
