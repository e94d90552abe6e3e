"""CLI tests of ``strobostereo match`` and ``strobostereo reconstruct``."""

import json
import subprocess
import sys

import numpy as np
import pytest

from strobostereo.cli.main import main
from strobostereo.io.cloud import read_ply
from strobostereo.io.images import write_png_atomic
from strobostereo.io.pfm import read_pfm
from strobostereo.stereo.tests._synth import make_rig, render_plane, shifted_pair


def _u16(a):
    return np.clip(a * 60000 + 2000, 0, 65535).astype(np.uint16)


@pytest.fixture(scope="module")
def rectified(tmp_path_factory):
    d = tmp_path_factory.mktemp("rect")
    left, right, truth = shifted_pair(shape=(120, 180), d0=9.6, noise=0.004, seed=5)
    write_png_atomic(d / "l.png", _u16(left))
    write_png_atomic(d / "r.png", _u16(right))
    write_png_atomic(d / "small.png", _u16(right[:, :-10]))
    return d, truth


def test_match_fast_writes_middlebury_pfm(rectified, tmp_path):
    d, truth = rectified
    out = tmp_path / "disp.pfm"
    rc = main(["match", str(d / "l.png"), str(d / "r.png"), "--max-disparity", "32", "-o", str(out)])
    assert rc == 0
    disp = read_pfm(out)
    assert disp.shape == truth.shape
    assert np.isinf(disp).any()  # unknown = inf (left border has no match)
    ok = np.isfinite(disp)
    assert ok.mean() > 0.5
    assert abs(np.median(disp[ok] - truth[ok])) < 0.3


def test_match_precise_json_is_clean(rectified, tmp_path):
    d, truth = rectified
    out = tmp_path / "disp.pfm"
    p = subprocess.run([sys.executable, "-m", "strobostereo.cli.main", "match", str(d / "l.png"), str(d / "r.png"),
                        "--max-disparity", "32", "--mode", "precise", "--step", "6", "-o", str(out), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    js = json.loads(p.stdout)
    assert js["mode"] == "precise" and 0 <= js["low_confidence_fraction"] <= 1
    disp = read_pfm(out)
    ok = np.isfinite(disp)
    assert abs(np.median(disp[ok] - truth[ok])) < 0.01


def test_match_bad_inputs_exit_2(rectified, tmp_path, capsys):
    d, _ = rectified
    out = str(tmp_path / "x.pfm")
    assert main(["match", str(d / "l.png"), str(d / "small.png"), "--max-disparity", "32", "-o", out]) == 2
    assert "small.png" in capsys.readouterr().err
    assert main(["match", str(d / "l.png"), str(d / "nope.png"), "--max-disparity", "32", "-o", out]) == 2
    assert main(["match", str(d / "l.png"), str(d / "r.png"), "--max-disparity", "-5", "-o", out]) == 2
    assert "--max-disparity" in capsys.readouterr().err
    assert main(["match", str(d / "l.png"), str(d / "r.png"), "--max-disparity", "32", "--mode", "x", "-o", out]) == 2


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    cal = make_rig()
    L, R, Z = render_plane(cal, noise=0.003)
    cal.save(d / "calib.json")
    write_png_atomic(d / "l.png", _u16(L))
    write_png_atomic(d / "r.png", _u16(R))
    small = make_rig(size=(300, 240))
    small.save(d / "other.json")
    return d, Z


@pytest.mark.parametrize("mode", ["fast", "precise"])
def test_reconstruct_writes_cloud_and_depth(calibrated, tmp_path, mode):
    d, Z = calibrated
    ply, dep = tmp_path / "c.ply", tmp_path / "d.npy"
    rc = main(["reconstruct", str(d / "l.png"), str(d / "r.png"), "--calib", str(d / "calib.json"), "-o", str(ply),
               "--depth", str(dep), "--mode", mode, "--min-depth-mm", "250", "--max-depth-mm", "350"])
    assert rc == 0
    cloud = read_ply(ply)
    assert len(cloud) > 500
    assert np.all(np.isfinite(cloud.xyz_mm))
    z = np.load(dep)
    ok = np.isfinite(z)
    err = z[ok] - Z[ok]
    tol = 1.0 if mode == "fast" else 0.02  # mm at 300 mm; precise: σ_Z ≈ 0.01 mm here
    assert abs(np.median(err)) < tol
    if mode == "precise":
        assert np.all(np.isfinite(cloud.sigma_mm)) and np.median(cloud.sigma_mm) < 0.05


def test_reconstruct_calibration_for_other_size_exit_2(calibrated, tmp_path, capsys):
    d, _ = calibrated
    rc = main(["reconstruct", str(d / "l.png"), str(d / "r.png"), "--calib", str(d / "other.json"),
               "-o", str(tmp_path / "c.ply"), "--mode", "fast"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "calibration is for 300×240" in err
    assert not (tmp_path / "c.ply").exists()


def test_reconstruct_warns_when_calibration_does_not_rectify(shared_data, tmp_path, capsys):
    """DICe's static pair with its VIC-3D calibration as parsed leaves a row offset: say so, loudly."""
    from strobostereo.stereo.vic3d import read_vic3d_calibration

    d = shared_data("dice_static_speckle")
    read_vic3d_calibration(d / "cal.xml").save(tmp_path / "calib.json")
    rc = main(["reconstruct", str(d / "img_0000_0.tif"), str(d / "img_0000_1.tif"), "--calib",
               str(tmp_path / "calib.json"), "-o", str(tmp_path / "c.ply"), "--mode", "fast", "--json"])
    assert rc == 0
    cap = capsys.readouterr()
    js = json.loads(cap.out)
    assert js["calibration_fits_images"] is False and abs(js["row_offset_px"]) > 1
    assert "does not fit these images" in cap.err


def test_reconstruct_clean_removes_outliers(calibrated, tmp_path, capsys):
    d, _ = calibrated
    ply = tmp_path / "c.ply"
    rc = main(["reconstruct", str(d / "l.png"), str(d / "r.png"), "--calib", str(d / "calib.json"), "-o", str(ply),
               "--mode", "fast", "--min-depth-mm", "250", "--max-depth-mm", "350", "--clean", "--json"])
    assert rc == 0
    js = json.loads(capsys.readouterr().out)
    cloud = read_ply(ply)
    assert js["points"] == len(cloud) and js["outliers_removed"] >= 0
    # the cleaned cloud lies on the plane: no point far from the true depth range
    assert np.all((cloud.xyz_mm[:, 2] > 250) & (cloud.xyz_mm[:, 2] < 350))


def test_reconstruct_rectified_grid_and_bad_grid(calibrated, tmp_path, capsys):
    d, _ = calibrated
    ply, dep = tmp_path / "c.ply", tmp_path / "d.npy"
    args = ["reconstruct", str(d / "l.png"), str(d / "r.png"), "--calib", str(d / "calib.json"), "-o", str(ply),
            "--mode", "fast", "--min-depth-mm", "250", "--max-depth-mm", "350"]
    assert main(args + ["--depth", str(dep), "--grid", "rectified", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["grid"] == "rectified"
    z = np.load(dep)
    assert 250 < np.nanmedian(z) < 350  # the scene's plane lies at about 300 mm
    assert main(args + ["--grid", "camera"]) == 2
    assert "--grid" in capsys.readouterr().err
