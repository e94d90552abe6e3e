"""CLI: ``strobostereo simulate``."""

import json
import subprocess
import sys

import numpy as np

from strobostereo.cli.main import main
from strobostereo.io.runstore import iter_frames, read_manifest


def test_simulate_cli_writes_run(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["simulate", "plate", "-o", str(out), "--frames", "2", "--scale", "0.125", "--seed", "3",
               "-p", "speckle_mm=0.6", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 2 and summary["image_size"] == [160, 120]
    m = read_manifest(out)
    assert m.complete and len(m.frames) == 2
    truth = json.loads((out / "truth.json").read_text())
    assert "calibration" in truth and truth["scene"]["name"] == "plate"
    assert (out / truth["frames"][0]["depth_left"]).is_file()


def test_simulate_cli_deterministic(tmp_path):
    runs = []
    for name in ("a", "b"):
        rc = main(["simulate", "gauge-pin", "-o", str(tmp_path / name), "--frames", "2", "--scale", "0.125",
                   "--seed", "7", "-p", "speckle_mm=0.6", "--lighting", "uv"])
        assert rc == 0
        runs.append([p.left for p in iter_frames(tmp_path / name)])
    assert all(np.array_equal(a, b) for a, b in zip(*runs))


def test_simulate_cli_bad_input_exit_2(tmp_path, capsys):
    assert main(["simulate", "teapot", "-o", str(tmp_path / "x")]) == 2
    assert "unknown scene 'teapot'" in capsys.readouterr().err
    assert main(["simulate", "gauge-pin", "-o", str(tmp_path / "y"), "--rpm", "6000", "--pulse-us", "20000",
                 "--scale", "0.125"]) == 2
    assert "longer than one revolution" in capsys.readouterr().err
    assert main(["simulate", "gauge-pin", "-o", str(tmp_path / "z"), "-p", "material=gold"]) == 2
    assert "unknown material" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()


def test_simulate_cli_subprocess_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "strobostereo.cli.main", "simulate", "gauge-pin", "-o", str(tmp_path / "r"),
                        "-p", "radius_mm=-2"], capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "radius_mm" in r.stderr


def test_simulate_cli_rig_toml(tmp_path, capsys):
    toml = tmp_path / "rig.toml"
    toml.write_text(
        'name = "tiny"\n[camera]\nwidth_px = 128\nheight_px = 96\npixel_um = "37.5 um"\nfocal_mm = 27.4\n'
        '[geometry]\nbaseline_mm = "40 mm"\nworking_distance_mm = 140\n'
    )
    out = tmp_path / "run"
    assert main(["simulate", "board", "-o", str(out), "--frames", "2", "--rig", str(toml), "--json"]) == 0
    truth = json.loads((out / "truth.json").read_text())
    assert truth["calibration"]["image_size"] == [128, 96]
    assert abs(np.linalg.norm(truth["calibration"]["T"]) - 40.0) < 1e-9
    assert "board_pose_left" in truth["frames"][1]
    capsys.readouterr()
    toml.write_text(toml.read_text().replace('baseline_mm = "40 mm"', 'baseline_mm = "4 cm"'))
    assert main(["simulate", "board", "-o", str(tmp_path / "r2"), "--rig", str(toml)]) == 2
    assert "baseline_mm" in capsys.readouterr().err
