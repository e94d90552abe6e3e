import numpy as np
import pytest

from strobostereo.core import PointCloud
from strobostereo.core.errors import InputError
from strobostereo.io.cloud import read_ply, write_ply
from strobostereo.io.pfm import read_pfm, write_pfm


def test_pfm_roundtrip_middlebury_conventions(tmp_path):
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    a[1, 2] = np.nan
    p = write_pfm(tmp_path / "d.pfm", a)
    raw = p.read_bytes()
    assert raw.startswith(b"Pf\n4 3\n-1.0\n")
    # bottom row first in the raster
    first = np.frombuffer(raw[len(b"Pf\n4 3\n-1.0\n"):][:16], "<f4")
    np.testing.assert_array_equal(first, a[2])
    b = read_pfm(p)
    assert np.isinf(b[1, 2])
    b[1, 2] = np.nan
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_array_equal(a[np.isfinite(a)], b[np.isfinite(b)])


def test_pfm_big_endian_and_truncated(tmp_path):
    a = np.array([[1.5, -2.0], [3.0, 4.0]], np.float32)
    (tmp_path / "be.pfm").write_bytes(b"Pf\n2 2\n1.0\n" + a[::-1].astype(">f4").tobytes())
    np.testing.assert_array_equal(read_pfm(tmp_path / "be.pfm"), a)
    (tmp_path / "t.pfm").write_bytes(b"Pf\n2 2\n-1.0\n" + b"\0" * 5)
    with pytest.raises(InputError, match="truncated"):
        read_pfm(tmp_path / "t.pfm")


def test_ply_roundtrip_with_trimesh(tmp_path):
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(50, 3)) * 10 + [0, 0, 300]
    c = PointCloud(xyz, confidence=rng.uniform(size=50), sigma_mm=rng.uniform(size=50) * 1e-3)
    p = write_ply(tmp_path / "c.ply", c)
    back = read_ply(p)
    np.testing.assert_allclose(back.xyz_mm, xyz, rtol=1e-6)
    np.testing.assert_allclose(back.sigma_mm, c.sigma_mm, rtol=1e-6)
    import trimesh

    pc = trimesh.load(p)
    np.testing.assert_allclose(np.asarray(pc.vertices), xyz, rtol=1e-6)
    assert "confidence" in pc.metadata["_ply_raw"]["vertex"]["data"].dtype.names
