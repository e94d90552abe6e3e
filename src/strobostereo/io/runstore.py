"""The run store: one folder per acquisition (real rig or digital twin).

Layout::

    RUN/
      manifest.json        # rig, calibration (path or embedded), plan, frames[], events[]
      left/000000.png      # 8/16-bit greyscale, written atomically
      right/000000.png
      truth/...            # only for twin runs (ground truth, see strobostereo.twin)

Each frame record holds ``index, trigger_index, angle_deg, encoder_count, timestamp, left, right``.
Images are written first (atomically), then the manifest is rewritten atomically, so a crash at any
point keeps every frame whose record reached the manifest, and :meth:`RunWriter.open` can resume.
Frames are paired by ``trigger_index`` only.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from strobostereo.core.errors import InputError
from strobostereo.core.frames import FramePair
from strobostereo.io.atomic import write_json_atomic
from strobostereo.io.images import read_image, write_png_atomic

MANIFEST = "manifest.json"
RUNSTORE_SCHEMA_VERSION = 1


class FrameRecord(BaseModel):
    model_config = ConfigDict(extra="allow")
    index: int
    trigger_index: int
    angle_deg: float
    encoder_count: int | None = None
    timestamp: float | None = None
    left: str
    right: str


class Manifest(BaseModel):
    model_config = ConfigDict(extra="allow")
    schema_: str = Field(default="strobostereo.run", alias="schema")
    version: int = RUNSTORE_SCHEMA_VERSION
    rig: dict | str = Field(default_factory=dict)
    calibration: dict | str | None = None
    plan: dict = Field(default_factory=dict)
    frames: list[FrameRecord] = Field(default_factory=list)
    events: list[dict] = Field(default_factory=list)
    complete: bool = False


class RunWriter:
    """Append frames to a run folder, crash-safely."""

    def __init__(self, root: str | os.PathLike, manifest: Manifest):
        self.root = Path(root)
        self.manifest = manifest

    @classmethod
    def create(cls, root, rig: dict | str | None = None, calibration: dict | str | None = None,
               plan: dict | None = None, overwrite: bool = False, **extra: Any) -> "RunWriter":
        root = Path(root)
        if (root / MANIFEST).exists() and not overwrite:
            raise InputError(str(root), "already holds a run (manifest.json); choose another folder or resume it")
        (root / "left").mkdir(parents=True, exist_ok=True)
        (root / "right").mkdir(parents=True, exist_ok=True)
        m = Manifest(rig=rig or {}, calibration=calibration, plan=plan or {}, **extra)
        w = cls(root, m)
        w.flush()
        return w

    @classmethod
    def open(cls, root) -> "RunWriter":
        """Reopen an interrupted run to append more frames."""
        return cls(Path(root), read_manifest(root))

    @property
    def trigger_indices(self) -> set[int]:
        return {f.trigger_index for f in self.manifest.frames}

    def add(self, pair: FramePair, **extra: Any) -> FrameRecord:
        idx = len(self.manifest.frames)
        name = f"{pair.trigger_index:06d}.png"
        write_png_atomic(self.root / "left" / name, np.asarray(pair.left))
        write_png_atomic(self.root / "right" / name, np.asarray(pair.right))
        rec = FrameRecord(
            index=idx,
            trigger_index=int(pair.trigger_index),
            angle_deg=float(pair.angle_deg),
            encoder_count=None if pair.encoder_count is None else int(pair.encoder_count),
            timestamp=time.time() if pair.timestamp is None else float(pair.timestamp),
            left=f"left/{name}",
            right=f"right/{name}",
            **extra,
        )
        self.manifest.frames.append(rec)
        self.flush()
        return rec

    def event(self, kind: str, **info: Any) -> None:
        self.manifest.events.append({"kind": kind, "time": time.time(), **info})
        self.flush()

    def finish(self) -> None:
        self.manifest.complete = True
        self.flush()

    def flush(self) -> None:
        write_json_atomic(self.root / MANIFEST, self.manifest.model_dump(by_alias=True, mode="json"))


def read_manifest(root: str | os.PathLike) -> Manifest:
    p = Path(root) / MANIFEST
    if not p.is_file():
        raise InputError(str(root), "is not a run folder (no manifest.json)")
    try:
        return Manifest.model_validate(json.loads(p.read_text()))
    except json.JSONDecodeError as e:
        raise InputError(str(p), f"not valid JSON ({e})") from None
    except ValidationError as e:
        err = e.errors()[0]
        loc = ".".join(str(x) for x in err["loc"])
        raise InputError(f"{p}: field '{loc}'", err["msg"]) from None


def iter_frames(root: str | os.PathLike) -> Iterator[FramePair]:
    """Yield the run's frame pairs in trigger order."""
    root = Path(root)
    m = read_manifest(root)
    for rec in sorted(m.frames, key=lambda r: r.trigger_index):
        yield FramePair(
            left=read_image(root / rec.left),
            right=read_image(root / rec.right),
            index=rec.index,
            trigger_index=rec.trigger_index,
            angle_deg=rec.angle_deg,
            encoder_count=rec.encoder_count,
            timestamp=rec.timestamp,
        )
