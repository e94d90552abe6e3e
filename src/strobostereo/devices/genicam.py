"""Real cameras: GenICam (GigE Vision / USB3 Vision / any GenTL producer) through harvesters.

Hardware trigger uses the SFNC features (Standard Features Naming Convention 2.x, §"Acquisition
Control" and §"Digital I/O Control"): ``TriggerSelector=FrameStart``, ``TriggerMode=On``,
``TriggerSource=Line1``, ``TriggerActivation=RisingEdge``; ``LineSelector=Line1``,
``LineMode=Input``; ``ExposureTime`` in µs (``ExposureTimeAbs`` on older GigE cameras). When the
camera has them, ``CounterSelector=Counter1``, ``CounterEventSource=Line1`` counts trigger edges
(reset at ``AcquisitionStart``) and chunk ``CounterValue`` stamps each frame with that count;
without them the frame count is the transport's block id (a missed trigger is then caught only
by the timestamp check of :mod:`strobostereo.devices.pairing`).

Test double: genicam's bundled GenTL producer ``viky.cti`` (free-running; it has none of the
trigger features, so :func:`configure_sfnc_trigger` is tested on a node-map double as well).
Install: ``pip install -e '.[genicam]'``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from strobostereo.core.errors import InputError
from strobostereo.devices.base import CameraBase
from strobostereo.devices.protocols import CameraFrame, DeviceDisconnected, DeviceError


def viky_cti() -> Path | None:
    """Path of the GenTL simulator bundled with the ``genicam`` wheel, or None."""
    try:
        import genicam
    except ImportError:
        return None
    p = Path(genicam.__file__).parent / "viky.cti"
    return p if p.is_file() else None


def open_harvester(cti: str | os.PathLike):
    """A harvesters ``Harvester`` with the GenTL producer ``cti`` loaded and devices listed."""
    try:
        from harvesters.core import Harvester
    except ImportError:
        raise InputError("cameras.backend 'genicam'", "needs harvesters: pip install 'strobostereo[genicam]'") from None
    p = Path(cti)
    if not p.is_file():
        raise InputError(f"cameras.cti '{cti}'", "GenTL producer file not found")
    h = Harvester()
    h.add_file(str(p))
    h.update()
    if not h.device_info_list:
        h.reset()
        raise InputError(f"cameras.cti '{cti}'", "the GenTL producer lists no camera")
    return h


def _has(nm, name: str) -> bool:
    try:
        node = getattr(nm, name)
    except (AttributeError, LookupError):
        return False
    return node is not None


def _set(nm, name: str, value) -> None:
    try:
        getattr(nm, name).value = value
    except Exception as e:  # genicam raises its own types (AccessException, ...)
        raise DeviceError(f"cannot set {name} = {value!r}: {e}") from None


def configure_sfnc_trigger(nm, *, exposure_us: float, hardware_trigger: bool = True,
                           source: str = "Line1", activation: str = "RisingEdge") -> dict[str, Any]:
    """Write the SFNC trigger, line and exposure features to a GenICam node map.

    Returns what was set (and whether a hardware trigger counter is available). Raises
    :class:`DeviceError` naming the first missing feature a hardware trigger needs.
    """
    done: dict[str, Any] = {}
    if hardware_trigger:
        missing = [f for f in ("TriggerSelector", "TriggerMode", "TriggerSource") if not _has(nm, f)]
        if missing:
            raise DeviceError(f"camera has no SFNC {', '.join(missing)}: it cannot be hardware-triggered")
        if _has(nm, "LineSelector"):
            _set(nm, "LineSelector", source)
            done["LineSelector"] = source
            if _has(nm, "LineMode"):
                _set(nm, "LineMode", "Input")
                done["LineMode"] = "Input"
        _set(nm, "TriggerSelector", "FrameStart")
        _set(nm, "TriggerMode", "On")
        _set(nm, "TriggerSource", source)
        done.update(TriggerSelector="FrameStart", TriggerMode="On", TriggerSource=source)
        if _has(nm, "TriggerActivation"):
            _set(nm, "TriggerActivation", activation)
            done["TriggerActivation"] = activation
        counter = all(_has(nm, f) for f in ("CounterSelector", "CounterEventSource", "ChunkModeActive", "ChunkSelector"))
        if counter:
            _set(nm, "CounterSelector", "Counter1")
            _set(nm, "CounterEventSource", source)
            if _has(nm, "CounterResetSource"):
                _set(nm, "CounterResetSource", "AcquisitionStart")
            _set(nm, "ChunkModeActive", True)
            _set(nm, "ChunkSelector", "CounterValue")
            if _has(nm, "ChunkEnable"):
                _set(nm, "ChunkEnable", True)
        done["trigger_counter"] = "chunk" if counter else "block_id"
    else:
        if _has(nm, "TriggerMode"):
            if _has(nm, "TriggerSelector"):
                _set(nm, "TriggerSelector", "FrameStart")
            _set(nm, "TriggerMode", "Off")
            done["TriggerMode"] = "Off"
        done["trigger_counter"] = "block_id"
    for feat in ("ExposureTime", "ExposureTimeAbs"):
        if _has(nm, feat):
            _set(nm, feat, float(exposure_us))
            done[feat] = float(exposure_us)
            break
    else:
        if hardware_trigger:
            raise DeviceError("camera has no SFNC ExposureTime (nor ExposureTimeAbs)")
        done["ExposureTime"] = None  # free-running simulator without exposure control
    return done


def _to_gray(data: np.ndarray, h: int, w: int, fmt: str) -> np.ndarray:
    import cv2

    if fmt.startswith("Mono"):
        return data.reshape(h, w).copy()
    ch = data.size // (h * w)
    img = data.reshape(h, w, ch)
    code = {3: cv2.COLOR_RGB2GRAY, 4: cv2.COLOR_RGBA2GRAY}.get(ch)
    if code is None:
        raise DeviceError(f"unsupported pixel format {fmt}")
    return cv2.cvtColor(img, code)


class HarvestersCamera(CameraBase):
    """One GenICam camera through a shared harvesters ``Harvester``.

    ``device``: serial number or id (``None``: first device for ``left``, second for ``right``).
    """

    def __init__(self, name: str, harvester, device: str | None = None, *, trigger_source: str = "Line1"):
        super().__init__(name)
        self.h = harvester
        self.device = device
        self.trigger_source = trigger_source
        self.ia = None
        self.features: dict[str, Any] = {}
        self._first_id: int | None = None
        self.initialize()

    def _do_initialize(self) -> None:
        infos = self.h.device_info_list
        if self.device is None:
            k = {"left": 0, "right": 1}.get(self.name, 0)
            if k >= len(infos):
                raise InputError(f"camera '{self.name}'", f"only {len(infos)} GenICam device(s) found")
            self.ia = self.h.create(k)
        else:
            for key in ("serial_number", "id_", "user_defined_name"):
                if any(getattr(i, key, None) == self.device for i in infos):
                    self.ia = self.h.create({key: self.device})
                    break
            else:
                found = ", ".join(str(i.serial_number) for i in infos)
                raise InputError(f"cameras.{self.name} '{self.device}'", f"no such GenICam device (found: {found})")

    def _do_configure(self, exposure_us: float, hardware_trigger: bool) -> None:
        self.features = configure_sfnc_trigger(self.ia.remote_device.node_map, exposure_us=exposure_us,
                                               hardware_trigger=hardware_trigger, source=self.trigger_source)

    def reset_timestamp(self) -> bool:
        """Zero the camera's timestamp counter (SFNC ``TimestampReset``; GigE ``GevTimestampControlReset``)."""
        nm = self.ia.remote_device.node_map
        for feat in ("TimestampReset", "GevTimestampControlReset"):
            if _has(nm, feat):
                try:
                    getattr(nm, feat).execute()
                    return True
                except Exception:
                    return False
        return False

    def _do_enable(self) -> None:
        self._first_id = None
        try:
            self.ia.start()
        except Exception as e:
            raise DeviceDisconnected(f"camera '{self.name}'", str(e)) from None

    def _do_disable(self) -> None:
        try:
            self.ia.stop()
        except Exception:
            pass

    def _do_shutdown(self) -> None:
        if self.ia is not None:
            self.ia.destroy()
            self.ia = None

    def _do_grab(self, timeout_s: float) -> CameraFrame | None:
        try:
            buf = self.ia.try_fetch(timeout=max(timeout_s, 1e-3))
        except Exception as e:  # transport errors: the device is gone
            raise DeviceDisconnected(f"camera '{self.name}'", str(e)) from None
        if buf is None:
            return None
        with buf:
            comp = buf.payload.components[0]
            img = _to_gray(np.asarray(comp.data), comp.height, comp.width, str(comp.data_format))
            try:
                ts = buf.timestamp_ns
            except Exception:  # GenTL NotAvailable: the producer gives no timestamps
                ts = None
            fid = int(buf.frame_id) if getattr(buf, "frame_id", None) is not None else None
            counter = None
            if self.features.get("trigger_counter") == "chunk":
                try:
                    counter = int(self.ia.remote_device.node_map.ChunkCounterValue.value)
                except Exception:
                    counter = None
        if counter is None:
            if self._first_id is None:
                self._first_id = fid or 0
            counter = (fid or 0) - self._first_id
        return CameraFrame(image=img, trigger_counter=counter, timestamp_s=ts * 1e-9 if ts else None, frame_id=fid)
