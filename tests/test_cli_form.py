"""CLI: ``strobostereo form FILE --feature circle|cylinder [--upr N] [--json]``."""

import json
import subprocess
import sys

import numpy as np
import pytest

from strobostereo.cli.main import main
from strobostereo.io.pointsets import write_points_csv, write_points_ply


def lobed_csv(path, n=360, k=3, R=20.0, A=0.004, c=(0.012, -0.008)):
    th = 2 * np.pi * np.arange(n) / n
    r = R + A * np.cos(k * th)
    return write_points_csv(path, np.c_[c[0] + r * np.cos(th), c[1] + r * np.sin(th)], comment="3-lobe test circle")


def cylinder_points(n_sec=6, n_pt=72, R=12.0, A=0.0025):
    d = np.array([0.0008, 0.0003, 1.0])
    d /= np.linalg.norm(d)
    u = np.array([1.0, 0, 0]) - d[0] * d
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    t = 2 * np.pi * np.arange(n_pt) / n_pt
    r = R + A * np.cos(3 * t)
    return np.vstack([np.array([0.03, -0.02, 0]) + s * d + r[:, None] * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
                      for s in np.linspace(-15, 15, n_sec)])


def test_circle_json(tmp_path, capsys):
    p = lobed_csv(tmp_path / "c.csv")
    assert main(["form", str(p), "--feature", "circle", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    par = out["parameters"]
    for ref in ("LSCI", "MZCI", "MCCI", "MICI"):
        assert par[f"RONt_{ref}"]["unit"] == "um"
        assert par[f"RONt_{ref}"]["value"] == pytest.approx(8.0, abs=1e-6)
        assert par[f"radius_{ref}"]["unit"] == "mm"
        assert par[f"centre_x_{ref}"]["value"] == pytest.approx(0.012, abs=1e-9)
    assert par["radius_MCCI"]["value"] == pytest.approx(20.004, abs=1e-9)
    assert out["certified"] == {"MZCI": True, "MCCI": True, "MICI": True}


def test_circle_text_table(tmp_path, capsys):
    p = lobed_csv(tmp_path / "c.csv")
    assert main(["form", str(p), "--feature", "circle"]) == 0
    out = capsys.readouterr().out
    assert "RONt_MZCI" in out and "8.0000" in out and "µm" in out and "mm" in out


def test_circle_upr(tmp_path, capsys):
    p = lobed_csv(tmp_path / "c.csv", n=720, k=20, A=0.002)
    assert main(["form", str(p), "--feature", "circle", "--upr", "15", "--json"]) == 0
    par = json.loads(capsys.readouterr().out)["parameters"]
    h = np.exp(-np.pi * (np.sqrt(np.log(2) / np.pi) * 20 / 15) ** 2)
    assert par["RONt_MZCI"]["value"] == pytest.approx(4.0 * h, abs=1e-6)


def test_cylinder_json_from_ply(tmp_path, capsys):
    p = write_points_ply(tmp_path / "cyl.ply", cylinder_points(), {"confidence": np.ones(6 * 72)})
    assert main(["form", str(p), "--feature", "cylinder", "--json"]) == 0
    par = json.loads(capsys.readouterr().out)["parameters"]
    for ref in ("LSCY", "MZCY", "MCCY", "MICY"):
        assert par[f"CYLt_{ref}"]["value"] == pytest.approx(5.0, abs=1e-6)
        assert par[f"CYLt_{ref}"]["unit"] == "um"
        assert par[f"axis_dir_z_{ref}"]["unit"] == "1"
    assert par["radius_LSCY"]["value"] == pytest.approx(12.0, abs=1e-10)
    assert par["n_sections"]["value"] == 6
    assert par["STRt_MZLI"]["value"] < 1e-6
    assert par["section_00_diameter"]["value"] == pytest.approx(24.0, abs=1e-9)
    assert par["RONt_MZCI_sections_mean"]["value"] == pytest.approx(5.0, abs=1e-6)
    assert par["RONt_MZCI_sections_std"]["value"] < 1e-6 and par["diameter_std"]["unit"] == "um"


def test_open_arc_reports_ls_and_says_why_the_others_are_missing(tmp_path, capsys):
    p = tmp_path / "arc.csv"
    p.write_text("x,y\n1,7\n2,6\n5,8\n7,7\n9,5\n3,7\n")  # Gander et al. 1994 points
    assert main(["form", str(p), "--feature", "circle", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "RONt_LSCI" in out["parameters"] and "RONt_MICI" not in out["parameters"]
    assert any("MICI not reported" in n for n in out["notes"])


@pytest.mark.parametrize("body,feature,match", [
    ("x_mm,y_mm\n0,0\n1,1\n", "circle", "at least 3"),
    ("x_mm,y_mm\n0,0\n1,1\n2,2\n3,3\n", "circle", "collinear"),
    ("x_mm,y_mm\n0,0\n1,nan\n2,1\n", "circle", "NaN"),
    ("x_mm;y_mm\n0;0\n", "circle", "expected the header"),
    ("x_mm,y_mm\n1,0\n0,1\n-1,0\n0,-1\n", "cylinder", "three columns"),
    ("x_mm,y_mm,z_mm\n1,0,0\n0,1,1\n-1,0,2\n0,-1,3\n", "circle", "constant z_mm"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, body, feature, match):
    p = tmp_path / "bad.csv"
    p.write_text(body)
    assert main(["form", str(p), "--feature", feature]) == 2
    err = capsys.readouterr().err
    assert match in err and str(p.name) in err and "Traceback" not in err


def test_bad_upr_and_missing_file(tmp_path, capsys):
    p = lobed_csv(tmp_path / "c.csv")
    assert main(["form", str(p), "--feature", "circle", "--upr", "-5"]) == 2
    assert "--upr" in capsys.readouterr().err
    assert main(["form", str(p), "--feature", "circle", "--upr", "500"]) == 2  # 360 points < 7·500
    assert "ISO 12181-2" in capsys.readouterr().err
    assert main(["form", str(tmp_path / "none.csv"), "--feature", "circle"]) == 2
    assert "not found" in capsys.readouterr().err


def test_json_stdout_is_clean_in_a_subprocess(tmp_path):
    p = lobed_csv(tmp_path / "c.csv")
    r = subprocess.run([sys.executable, "-m", "strobostereo.cli.main", "form", str(p), "--feature", "circle", "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["parameters"]["RONt_LSCI"]["value"] == pytest.approx(8.0, abs=1e-6)


def test_cylinder_upr(tmp_path, capsys):
    pts = cylinder_points(n_sec=3, n_pt=720)
    p = write_points_csv(tmp_path / "cyl.csv", pts)
    assert main(["form", str(p), "--feature", "cylinder", "--upr", "50", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    h3 = np.exp(-np.pi * (np.sqrt(np.log(2) / np.pi) * 3 / 50) ** 2)
    assert out["upr"] == 50
    assert out["parameters"]["CYLt_MZCY"]["value"] == pytest.approx(5.0 * h3, abs=1e-6)
    assert out["certified"]["MZCY"] is True


def test_line_straightness(tmp_path, capsys):
    x = np.arange(61) / 6.0
    p = write_points_csv(tmp_path / "line.csv", np.c_[x, 0.5 + 0.01 * x + 0.001 * np.sin(2 * np.pi * x * 3 / 10)])
    assert main(["form", str(p), "--feature", "line", "--json"]) == 0
    par = json.loads(capsys.readouterr().out)["parameters"]
    assert par["STRt_MZLI"]["value"] == pytest.approx(2.0 / np.sqrt(1 + 0.01**2), rel=1e-9)
    assert par["STRt_MZLI"]["unit"] == "um" and par["STRt_LSLI"]["value"] >= par["STRt_MZLI"]["value"]
    assert main(["form", str(p), "--feature", "line", "--upr", "50"]) == 2
    assert "--upr" in capsys.readouterr().err
