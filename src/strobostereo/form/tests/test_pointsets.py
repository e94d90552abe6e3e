"""CSV / PLY point sets (strobostereo.io.pointsets)."""

import numpy as np
import pytest

from strobostereo.core.errors import InputError
from strobostereo.io.pointsets import (
    read_point_cloud,
    read_points,
    read_points_csv,
    read_points_ply,
    write_points_csv,
    write_points_ply,
)


def test_csv_roundtrip_full_precision_and_comments(tmp_path):
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-20, 20, (40, 3))
    p = write_points_csv(tmp_path / "a.csv", xyz, comment="made by a test\nsecond line")
    text = p.read_text()
    assert text.startswith("# made by a test\n# second line\nx_mm,y_mm,z_mm\n")
    assert np.array_equal(read_points(p), xyz)
    q = tmp_path / "b.csv"
    q.write_text("# c1\n\nx_mm,y_mm\n# mid comment\n1,2\n3.5,-4e-3\n")
    np.testing.assert_array_equal(read_points_csv(q), [[1, 2], [3.5, -4e-3]])


@pytest.mark.parametrize("body,match", [
    ("a,b\n1,2\n", "expected the header"),
    ("x_mm,y_mm,z_mm,w\n1,2,3,4\n", "expected the header"),
    ("x_mm,y_mm\n1,2\n3\n", "line 3: expected 2 values"),
    ("x_mm,y_mm\n1,2\n3,abc\n", "line 3: non-numeric"),
    ("x_mm,y_mm\n1,2\nnan,3\n", "NaN or infinite coordinates \\(first on line 3\\)"),
    ("# only a comment\n", "no header"),
    ("x_mm,y_mm\n", "no points"),
])
def test_csv_errors_name_the_file(tmp_path, body, match):
    p = tmp_path / "bad.csv"
    p.write_text(body)
    with pytest.raises(InputError, match=match) as e:
        read_points(p)
    assert str(p) in str(e.value)


def test_missing_and_unknown_format(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_points(tmp_path / "nope.csv")
    (tmp_path / "x.stl").write_text("solid")
    with pytest.raises(InputError, match="unknown point-set format"):
        read_points(tmp_path / "x.stl")


def test_ply_roundtrip_double_and_extra_properties(tmp_path):
    rng = np.random.default_rng(1)
    xyz = rng.uniform(-20, 20, (30, 3)) + 1e-9  # digits beyond float32
    conf = rng.uniform(0, 1, 30)
    red = np.arange(30, dtype=np.uint8)
    p = write_points_ply(tmp_path / "c.ply", xyz, {"confidence": conf, "sigma_mm": conf * 1e-3, "red": red})
    got, props = read_points_ply(p)
    assert np.array_equal(got, xyz)
    assert set(props) == {"confidence", "sigma_mm", "red"}
    np.testing.assert_array_equal(props["red"], red)
    pc = read_point_cloud(p)
    np.testing.assert_array_equal(pc.confidence, conf)
    np.testing.assert_allclose(pc.sigma_mm, conf * 1e-3)
    assert set(pc.meta["properties"]) == {"red"}


def test_ascii_ply_with_extra_properties(tmp_path):
    p = tmp_path / "e.ply"
    p.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                 "property float z\nproperty float confidence\nproperty uchar red\nend_header\n"
                 "1 2 3 0.5 255\n4 5 6 0.25 0\n7 8 9 0.75 1\n")
    xyz, props = read_points_ply(p)
    np.testing.assert_array_equal(xyz, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    np.testing.assert_array_equal(props["confidence"], [0.5, 0.25, 0.75])
    np.testing.assert_array_equal(props["red"], [255, 0, 1])


def test_broken_ply(tmp_path):
    p = tmp_path / "broken.ply"
    p.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1\n")
    with pytest.raises(InputError) as e:
        read_points(p)
    assert str(p) in str(e.value)
