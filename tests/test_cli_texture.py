"""``strobostereo texture``: JSON contract, every parameter with a unit, errors exit 2."""

import json
import subprocess
import sys

import numpy as np
import pytest

from strobostereo.cli.main import main
from strobostereo.core.maps import HeightMap
from strobostereo.io.x3p import write_x3p


def test_profile_json(shared_data, capsys):
    f = shared_data("metrology/analytic_profiles") / "multisine_lc0p8.csv"
    assert main(["texture", str(f), "--lc-mm", "0.8", "--json", "--end", "truncated"]) == 0
    doc = json.loads(capsys.readouterr().out)
    p = doc["parameters"]
    assert p["Ra"] == {"value": pytest.approx(0.858727406, rel=1e-6), "unit": "um"}
    assert p["Rz"]["value"] == pytest.approx(3.942577491, rel=1e-6)
    assert p["RSm"]["unit"] == "mm" and p["Mr1"]["unit"] == "%" and p["Rsk"]["unit"] == "1"
    assert {"Wa", "Pa", "Rk", "Rpk", "Rvk", "Mr2", "Rmr", "Rdc", "Rdq"} <= set(p)
    assert all(set(v) == {"value", "unit"} for v in p.values())


def test_profile_auto_cutoff_and_groove(shared_data, capsys):
    f = shared_data("metrology/analytic_profiles") / "groove_A1_tilted.csv"
    assert main(["texture", str(f), "--json", "--groove", "A1"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["parameters"]["groove_depth"]["value"] == pytest.approx(2.0, abs=1e-9)
    assert doc["settings"]["lc_mm"] in (0.08, 0.25)  # the 1.2 mm profile only fits these


def test_x3p_map_json_subprocess(shared_data):
    f = shared_data("metrology/opengps_x3p_samples") / "KautschukInfiniteFocus.x3p"
    r = subprocess.run([sys.executable, "-m", "strobostereo.cli.main", "texture", str(f), "--json", "--level", "mean"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)  # stdout is clean JSON (progress goes to stderr)
    p = doc["parameters"]
    assert p["Sa"]["value"] == pytest.approx(2.705277, abs=2e-6) and p["Sa"]["unit"] == "um"
    assert p["Sal"]["unit"] == "mm" and p["Std"]["unit"] == "deg" and p["Sdr"]["unit"] == "%"
    assert len(p) == 19


def test_table_output(shared_data, capsys):
    f = shared_data("metrology/analytic_profiles") / "sine_single_P.csv"
    assert main(["texture", str(f), "--lc-mm", "0.8"]) == 0
    out = capsys.readouterr().out
    assert "Ra" in out and "µm" in out and "RSm" in out


def _err(capsys):
    return capsys.readouterr().err.replace("\n", " ")


def test_all_nan_map_exits_2(tmp_path, capsys):
    p = write_x3p(tmp_path / "nan.x3p", HeightMap(np.full((8, 8), np.nan), 0.001, 0.001))
    assert main(["texture", str(p)]) == 2
    err = _err(capsys)
    assert "no valid point" in err and "Traceback" not in err


def test_short_profile_exits_2(tmp_path, capsys):
    f = tmp_path / "short.csv"
    f.write_text("x_mm,z_um\n" + "\n".join(f"{i * 0.001},{np.sin(i / 5):.6f}" for i in range(500)))
    assert main(["texture", str(f), "--lc-mm", "0.8"]) == 2
    assert "shorter than the cutoff allows" in _err(capsys)


def test_non_uniform_csv_exits_2(tmp_path, capsys):
    f = tmp_path / "nu.csv"
    f.write_text("x_mm,z_um\n0,0\n0.001,1\n0.0025,0\n0.0035,1\n")
    assert main(["texture", str(f)]) == 2
    err = _err(capsys)
    assert "non-uniform sampling" in err and str(f.name) in err


def test_bad_file_and_option(tmp_path, capsys):
    assert main(["texture", str(tmp_path / "missing.csv")]) == 2
    assert "not found" in _err(capsys)
    f = tmp_path / "a.txt"
    f.write_text("x")
    assert main(["texture", str(f)]) == 2
    assert "unknown file type" in _err(capsys)
    g = tmp_path / "p.csv"
    g.write_text("x_mm,z_um\n" + "\n".join(f"{i * 0.001},0" for i in range(5000)))
    assert main(["texture", str(g), "--lc-mm", "-1"]) == 2
    assert "--lc-mm" in _err(capsys)


def test_map_groove_json(tmp_path, capsys):
    dx = 0.001
    x = np.arange(1201) * dx
    prof = 0.1 + 0.5 * x - 2.0 * ((x > 0.5) & (x < 0.7))
    p = write_x3p(tmp_path / "groove.x3p", HeightMap(np.tile(prof, (30, 1)), dx, dx))
    assert main(["texture", str(p), "--groove", "A1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["parameters"]["groove_depth"]["value"] == pytest.approx(2.0, abs=1e-9)


def test_x3p_profile_file(tmp_path, capsys):
    import x3pio

    x = np.arange(8000) * 0.0005
    p = tmp_path / "prf.x3p"
    x3pio.write(p, np.sin(2 * np.pi * x / 0.1) * 1e-6, x_scale=0.5e-6)
    assert main(["texture", str(p), "--lc-mm", "0.8", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["settings"]["kind"] == "profile"
    assert doc["parameters"]["Rq"]["value"] == pytest.approx(1 / np.sqrt(2), rel=1e-3)


def test_profile_sections_and_robust(shared_data, capsys):
    f = shared_data("metrology/analytic_profiles") / "multisine_lc0p8.csv"
    assert main(["texture", str(f), "--lc-mm", "0.8", "--json", "--sections"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rz = doc["sections"]["Rz"]
    assert rz["unit"] == "um" and len(rz["values"]) == 5
    assert np.mean(rz["values"]) == pytest.approx(doc["parameters"]["Rz"]["value"], rel=1e-12)
    assert main(["texture", str(f), "--lc-mm", "0.8", "--sections"]) == 0
    assert "per section" in capsys.readouterr().out
    g = shared_data("metrology/analytic_profiles") / "groove_A1_tilted.csv"
    assert main(["texture", str(g), "--lc-mm", "0.25", "--robust", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["settings"]["robust"] is True


def test_c_um_option_and_evaluation_length(shared_data, capsys):
    f = shared_data("metrology/analytic_profiles") / "multisine_lc0p8.csv"
    assert main(["texture", str(f), "--lc-mm", "0.8", "--json"]) == 0
    d0 = json.loads(capsys.readouterr().out)
    assert d0["settings"]["evaluation_mm"] == pytest.approx(4.0) and d0["settings"]["n_sections"] == 5
    assert main(["texture", str(f), "--lc-mm", "0.8", "--json", "--c-um", "1.0"]) == 0
    d1 = json.loads(capsys.readouterr().out)
    assert d1["parameters"]["Rmr"]["value"] < d0["parameters"]["Rmr"]["value"]  # fewer points above a higher c
