"""``rig.toml``: which devices an acquisition uses (simulated or real), validated by pydantic.

Units are in the key names (``rpm``, ``exposure_us``, ``timeout_s``); a value must be a plain
number in that unit. Unknown keys are refused by name (``extra="forbid"``), with the nearest
known key as a hint, so a typo or a wrong unit (``exposure_ms``) never falls back to a default.
``--rig sim`` is :data:`SIM_RIG`, the built-in simulated rig (no file needed).
"""

from __future__ import annotations

import difflib
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from strobostereo.core.errors import InputError

_UNITFUL = re.compile(r"^\s*[-+]?[\d.]+(e[-+]?\d+)?\s*[a-zA-Zµ/%°]+")


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")

    @field_validator("*", mode="before")
    @classmethod
    def _plain_number(cls, v, info):
        # "200 us", "1.5 rev/s": the unit belongs in the key name, the value is a plain number.
        name = info.field_name or ""
        ann = cls.model_fields[name].annotation if name in cls.model_fields else None
        if isinstance(v, str) and ann in (float, int, float | None, int | None) and _UNITFUL.match(v):
            unit = name.rsplit("_", 1)[-1] if "_" in name else name
            raise ValueError(f"give a plain number in the unit of the key name ({unit}), not {v!r}")
        return v


class SpindleCfg(_Section):
    rpm: float = Field(90.0, description="mean spindle speed, rev/min")
    ripple_pct: float = Field(0.5, ge=0, lt=50, description="simulated speed ripple, % of rpm")
    ripple_hz: float = Field(2.0, ge=0)
    index_jitter_counts: float = Field(0.2, ge=0, description="simulated index-pulse jitter, 1 σ, counts")

    @field_validator("rpm")
    @classmethod
    def _rpm(cls, v):
        if not math.isfinite(v) or v <= 0:
            raise ValueError(f"must be > 0 rev/min, got {v:g}")
        return v


class EncoderCfg(_Section):
    lines: int = Field(2048, gt=0)
    decoding: Literal[1, 2, 4] = 4


class PlanCfg(_Section):
    mode: Literal["phase-shifting", "phase-locked"] = "phase-shifting"
    images_per_rev: int = Field(18, gt=0)
    frames: int | None = Field(None, gt=0, description="frames to take (default: the whole schedule)")
    averaging: int = Field(1, gt=0)
    blur_budget_px: float = Field(0.5, gt=0)
    led_max_duty: float = Field(0.01, gt=0, le=1)
    part_radius_mm: float = Field(1.5875, gt=0)
    px_per_mm: float | None = Field(None, gt=0)


class ControllerCfg(_Section):
    backend: Literal["emulator", "serial"] = "emulator"
    port: str | None = None
    baud: int = Field(115200, gt=0)
    timeout_s: float = Field(2.0, gt=0)
    time_scale: float = Field(0.0, ge=0, description="emulator only: virtual/real time; 0 = as fast as possible")

    @model_validator(mode="after")
    def _port(self):
        if self.backend == "serial" and not self.port:
            raise ValueError("controller.backend = 'serial' needs controller.port (e.g. '/dev/ttyACM0')")
        return self


class CamerasCfg(_Section):
    backend: Literal["sim", "genicam"] = "sim"
    fps: float = Field(30.0, gt=0)
    exposure_us: float | None = Field(None, gt=0)
    readout_us: float | None = Field(None, ge=0)
    # sim
    renderer: Literal["auto", "twin", "speckle"] = "auto"
    scene: str = "end-mill"
    width_px: int = Field(160, gt=0)
    height_px: int = Field(120, gt=0)
    # genicam
    cti: str | None = None
    left: str | None = Field(None, description="genicam: serial number or id of the left camera")
    right: str | None = None
    trigger_source: str = "Line1"

    @model_validator(mode="after")
    def _genicam(self):
        if self.backend == "genicam" and not self.cti:
            raise ValueError("cameras.backend = 'genicam' needs cameras.cti (the GenTL producer file)")
        return self


class RigConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = "rig"
    spindle: SpindleCfg = Field(default_factory=SpindleCfg)
    encoder: EncoderCfg = Field(default_factory=EncoderCfg)
    plan: PlanCfg = Field(default_factory=PlanCfg)
    controller: ControllerCfg = Field(default_factory=ControllerCfg)
    cameras: CamerasCfg = Field(default_factory=CamerasCfg)

    @model_validator(mode="after")
    def _pairing(self):
        sim_c, sim_k = self.controller.backend == "emulator", self.cameras.backend == "sim"
        if sim_c != sim_k:
            raise ValueError("the emulated controller only triggers simulated cameras, and real cameras need the "
                             "real controller: use (emulator, sim) or (serial, genicam)")
        return self


SIM_RIG: dict[str, Any] = {"name": "sim"}


def _all_keys(model: type[BaseModel]) -> list[str]:
    return list(model.model_fields)


def parse_rig(d: dict, source: str = "rig") -> RigConfig:
    try:
        return RigConfig.model_validate(d)
    except ValidationError as e:
        err = e.errors()[0]
        loc = [str(x) for x in err["loc"]]
        key = ".".join(loc) or "(top level)"
        if err["type"] == "extra_forbidden":
            model: type[BaseModel] = RigConfig
            for part in loc[:-1]:
                model = model.model_fields[part].annotation
            hint = difflib.get_close_matches(loc[-1], _all_keys(model), n=1, cutoff=0.5)
            msg = "unknown key" + (f" (did you mean '{'.'.join(loc[:-1] + hint)}'? units are part of key names)"
                                   if hint else f"; known keys here: {', '.join(_all_keys(model))}")
        else:
            msg = err["msg"].removeprefix("Value error, ")
        raise InputError(f"{source}: key '{key}'", msg) from None


def load_rig_config(rig: str | os.PathLike) -> RigConfig:
    """``"sim"`` → the built-in simulated rig; otherwise read and validate a rig.toml file."""
    if str(rig) == "sim":
        return parse_rig(SIM_RIG, "--rig sim")
    p = Path(rig)
    if not p.is_file():
        raise InputError(f"--rig {p}", "file not found (give a rig.toml or 'sim')")
    try:
        d = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise InputError(str(p), f"not valid TOML ({e})") from None
    return parse_rig(d, str(p))


@dataclass
class Rig:
    """Opened devices of one rig (close() releases them all)."""

    config: RigConfig
    controller: Any
    cameras: dict[str, Any]
    emulator: Any = None
    spindle: Any = None
    closers: list = field(default_factory=list)

    def close(self) -> None:
        for c in [*self.cameras.values(), self.controller, self.emulator]:
            if c is not None:
                try:
                    c.close()
                except Exception:
                    pass
        for f in self.closers:
            try:
                f()
            except Exception:
                pass


def open_rig(cfg: RigConfig, *, seed: int = 0, sim_faults: dict | None = None) -> Rig:
    """Open the devices ``cfg`` names. ``sim_faults`` (tests only) is passed to the simulated devices:
    ``{"glitch_after": {...}, "left": {SimCamera kwargs}, "right": {...}}``."""
    faults = dict(sim_faults or {})
    cpr = cfg.encoder.lines * cfg.encoder.decoding
    if cfg.controller.backend == "emulator":
        from strobostereo.devices.emulator import FirmwareEmulator
        from strobostereo.devices.serial_controller import SerialStrobeController
        from strobostereo.devices.sim_camera import SimCamera, SpeckleRenderer, TwinRenderer, twin_available
        from strobostereo.devices.spindle import VirtualSpindle

        s = cfg.spindle
        spindle = VirtualSpindle(s.rpm, cpr, s.ripple_pct, s.ripple_hz, s.index_jitter_counts, seed=seed)
        emu = FirmwareEmulator(spindle, time_scale=cfg.controller.time_scale or None,
                               glitch_after=faults.get("glitch_after"))
        c = cfg.cameras
        use_twin = c.renderer == "twin" or (c.renderer == "auto" and twin_available())
        if use_twin:
            try:
                renderer = TwinRenderer(scene=c.scene, rpm=s.rpm, seed=seed, width_px=c.width_px)
            except (ImportError, AttributeError) as e:
                emu.close()
                raise InputError("cameras.renderer", f"'twin' needs strobostereo.twin ({e})") from None
        else:
            renderer = SpeckleRenderer(c.width_px, c.height_px, seed=0)  # the part's texture: same every session
        cams = {n: SimCamera(n, renderer, seed=seed, clock=emu.now, **faults.get(n, {})) for n in ("left", "right")}
        for cam in cams.values():
            emu.connect(cam.trigger_input)
        try:
            ctrl = SerialStrobeController(emu.port, cfg.controller.baud, cfg.controller.timeout_s)
        except Exception:
            emu.close()
            raise
        return Rig(cfg, ctrl, cams, emulator=emu, spindle=spindle)
    from strobostereo.devices.serial_controller import SerialStrobeController
    from strobostereo.devices.genicam import HarvestersCamera, open_harvester

    ctrl = SerialStrobeController(cfg.controller.port, cfg.controller.baud, cfg.controller.timeout_s)
    h = None
    try:
        h = open_harvester(cfg.cameras.cti)
        cams = {"left": HarvestersCamera("left", h, cfg.cameras.left, trigger_source=cfg.cameras.trigger_source),
                "right": HarvestersCamera("right", h, cfg.cameras.right, trigger_source=cfg.cameras.trigger_source)}
    except Exception:
        ctrl.close()
        if h is not None:
            h.reset()
        raise
    return Rig(cfg, ctrl, cams, closers=[h.reset])
