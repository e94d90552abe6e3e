"""Run store crash recovery (io/runstore.py): resume without losing a captured frame."""

from __future__ import annotations

import json

import numpy as np
import pytest

from strobostereo.core.frames import FramePair
from strobostereo.io import runstore as rs
from strobostereo.io.runstore import RunWriter, iter_frames, read_manifest


def pair(ti, v=None):
    a = np.full((6, 8), ti if v is None else v, np.uint16)
    return FramePair(a, a + 1, trigger_index=ti, angle_deg=ti * 20.0, encoder_count=ti * 455)


def test_manifest_keys_and_api_unchanged(tmp_path):
    w = RunWriter.create(tmp_path / "r", rig={"name": "x"}, calibration="calib.json", plan={"mode": "m"})
    w.add(pair(0), plan_index=0)
    w.finish()
    d = json.loads((tmp_path / "r" / "manifest.json").read_text())
    for k in ("schema", "version", "rig", "calibration", "plan", "frames", "events", "complete"):
        assert k in d
    assert set(d["frames"][0]) >= {"index", "trigger_index", "angle_deg", "encoder_count", "timestamp", "left", "right"}
    got = list(iter_frames(tmp_path / "r"))
    assert got[0].trigger_index == 0 and np.array_equal(got[0].right, pair(0).right)


def test_frame_written_but_manifest_update_lost_is_recovered(tmp_path, monkeypatch):
    w = RunWriter.create(tmp_path / "r", plan={})
    w.add(pair(0), plan_index=0)
    monkeypatch.setattr(RunWriter, "flush", lambda self, indent=None: None)  # the manifest write is "lost"
    w.add(pair(1), plan_index=1)
    monkeypatch.undo()
    assert [f.trigger_index for f in read_manifest(tmp_path / "r").frames] == [0]
    w2 = RunWriter.open(tmp_path / "r")
    assert [f.trigger_index for f in w2.manifest.frames] == [0, 1]
    assert w2.plan_indices == {0, 1}
    assert [e["kind"] for e in w2.manifest.events] == ["recovered_frame"]
    assert [f.trigger_index for f in read_manifest(tmp_path / "r").frames] == [0, 1]  # persisted
    # opening again recovers nothing twice
    assert RunWriter.open(tmp_path / "r").manifest.events == w2.manifest.events


def test_record_without_images_is_set_aside_and_tmp_files_removed(tmp_path, monkeypatch):
    w = RunWriter.create(tmp_path / "r", plan={})
    w.add(pair(0))
    real = rs.write_png_atomic

    def die(path, img):
        raise KeyboardInterrupt  # interrupted after the record, before the images

    monkeypatch.setattr(rs, "write_png_atomic", die)
    with pytest.raises(KeyboardInterrupt):
        w.add(pair(1))
    monkeypatch.setattr(rs, "write_png_atomic", real)
    (tmp_path / "r" / "left" / ".000001.png.abc.png.tmp").write_bytes(b"half")
    w2 = RunWriter.open(tmp_path / "r")
    kinds = [e["kind"] for e in w2.manifest.events]
    assert kinds == ["partial_write_removed", "incomplete_frame_discarded"]
    assert [f.trigger_index for f in w2.manifest.frames] == [0]
    assert (tmp_path / "r" / "records" / "discarded" / "000001.json").is_file()
    assert not list((tmp_path / "r" / "left").glob(".*.tmp"))


def test_unreadable_image_is_not_recovered(tmp_path, monkeypatch):
    w = RunWriter.create(tmp_path / "r", plan={})
    monkeypatch.setattr(RunWriter, "flush", lambda self, indent=None: None)
    w.add(pair(4))
    monkeypatch.undo()
    (tmp_path / "r" / "right" / "000004.png").write_bytes(b"\x89PNG truncated")
    w2 = RunWriter.open(tmp_path / "r")
    assert w2.manifest.frames == []
    assert w2.manifest.events[0]["kind"] == "incomplete_frame_discarded"


def test_trigger_report_and_next_index(tmp_path):
    w = RunWriter.create(tmp_path / "r", plan={})
    w.begin_session(0, 5)
    for ti in (0, 1, 3, 4):
        w.add(pair(ti))
    w.event("dropped_trigger", trigger_index=2, cameras=["left"])
    rep = w.trigger_report()
    assert rep["issued"] == 5 and rep["recorded"] == 4 and rep["missing_trigger_indices"] == [2]
    assert rep["events"] == {"dropped_trigger": 1}
    assert w.next_trigger_index() == 5  # indices are never reused, even after a resume
    assert RunWriter.open(tmp_path / "r").next_trigger_index() == 5


def test_open_refuses_non_run(tmp_path):
    from strobostereo.core.errors import InputError

    with pytest.raises(InputError, match="not a run folder"):
        RunWriter.open(tmp_path)


def test_overwrite_clears_stale_records(tmp_path, monkeypatch):
    w = RunWriter.create(tmp_path / "r", plan={})
    monkeypatch.setattr(RunWriter, "flush", lambda self, indent=None: None)
    w.add(pair(9))  # record + images on disk, not in the manifest
    monkeypatch.undo()
    RunWriter.create(tmp_path / "r", plan={}, overwrite=True)
    assert RunWriter.open(tmp_path / "r").manifest.frames == []
