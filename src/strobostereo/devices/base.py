"""Device base class: public methods hold the checks and state, backends fill ``_do_*`` hooks.

The split follows the design of python-microscope's ``Device`` (read, not copied: it is GPL):
a backend never re-implements state handling, so every backend behaves the same way to the
caller and the conformance suite can test the contract once.
"""

from __future__ import annotations

from typing import Any

from strobostereo.devices.protocols import DeviceError


class Device:
    """Lifecycle ``initialize → enable ⇄ disable → shutdown`` with settings by name."""

    name: str = "device"

    def __init__(self, name: str | None = None):
        if name is not None:
            self.name = name
        self._initialized = False
        self._enabled = False
        self._closed = False

    # --- lifecycle ------------------------------------------------------------------------
    def initialize(self) -> None:
        if self._closed:
            raise DeviceError(f"{self.name}: already shut down")
        if not self._initialized:
            self._do_initialize()
            self._initialized = True

    def enable(self) -> None:
        self.initialize()
        if not self._enabled:
            self._do_enable()
            self._enabled = True

    def disable(self) -> None:
        if self._enabled:
            self._enabled = False
            self._do_disable()

    def shutdown(self) -> None:
        if self._closed:
            return
        try:
            self.disable()
        finally:
            if self._initialized:
                self._do_shutdown()
            self._closed = True

    close = shutdown

    @property
    def enabled(self) -> bool:
        return self._enabled

    # --- settings -------------------------------------------------------------------------
    def get_setting(self, name: str) -> Any:
        return self._do_get_setting(name)

    def set_setting(self, name: str, value: Any) -> None:
        self.initialize()
        self._do_set_setting(name, value)

    # --- hooks (backends override) ---------------------------------------------------------
    def _do_initialize(self) -> None:
        pass

    def _do_enable(self) -> None:
        pass

    def _do_disable(self) -> None:
        pass

    def _do_shutdown(self) -> None:
        pass

    def _do_get_setting(self, name: str) -> Any:
        raise DeviceError(f"{self.name}: no setting '{name}'")

    def _do_set_setting(self, name: str, value: Any) -> None:
        raise DeviceError(f"{self.name}: no setting '{name}'")

    def __enter__(self):
        self.initialize()
        return self

    def __exit__(self, *exc):
        self.shutdown()


class CameraBase(Device):
    """Camera contract on top of :class:`Device`; backends implement ``_do_configure``,
    ``_do_grab`` and the lifecycle hooks."""

    def __init__(self, name: str):
        super().__init__(name)
        self.exposure_us: float | None = None
        self.hardware_trigger = True

    def configure(self, *, exposure_us: float, hardware_trigger: bool = True) -> None:
        if not exposure_us > 0:
            raise DeviceError(f"{self.name}: exposure must be > 0 µs, got {exposure_us}")
        if self.enabled:
            raise DeviceError(f"{self.name}: stop acquisition before configuring")
        self.initialize()
        self._do_configure(float(exposure_us), bool(hardware_trigger))
        self.exposure_us = float(exposure_us)
        self.hardware_trigger = bool(hardware_trigger)

    def start(self) -> None:
        if self.exposure_us is None:
            raise DeviceError(f"{self.name}: configure() before start()")
        self.enable()

    def stop(self) -> None:
        self.disable()

    def grab(self, timeout_s: float):
        if not self.enabled:
            raise DeviceError(f"{self.name}: start() before grab()")
        return self._do_grab(float(timeout_s))

    def _do_configure(self, exposure_us: float, hardware_trigger: bool) -> None:
        raise NotImplementedError

    def _do_grab(self, timeout_s: float):
        raise NotImplementedError


class StrobeControllerBase(Device):
    """Strobe controller contract on top of :class:`Device`: the table is checked here, once for
    every backend, before ``_do_arm`` sends it to the hardware."""

    counts_per_rev: int = 0

    def arm(self, flashes, *, pulse_width_us: float, base_trigger: int = 0) -> None:
        flashes = list(flashes)
        if not flashes:
            raise DeviceError(f"{self.name}: empty flash table")
        if not pulse_width_us > 0:
            raise DeviceError(f"{self.name}: pulse width must be > 0 µs, got {pulse_width_us}")
        cpr = self.counts_per_rev
        prev = None
        for k, f in enumerate(flashes):
            if f.revolution < 0 or (cpr and not 0 <= f.encoder_count < cpr):
                raise DeviceError(f"{self.name}: entry {k} needs revolution >= 0 and 0 <= count < {cpr}")
            pos = (f.revolution, f.encoder_count)
            if prev is not None and pos <= prev:
                raise DeviceError(f"{self.name}: entries must increase in (revolution, count); entry {k} does not")
            prev = pos
        self.initialize()
        self._do_arm(flashes, float(pulse_width_us), int(base_trigger))
        self._enabled = True

    def disarm(self) -> None:
        self._enabled = False
        self._do_disarm()

    def poll(self, timeout_s: float):
        return self._do_poll(float(timeout_s))

    def status(self) -> dict:
        return self._do_status()

    def trigger_count(self) -> int:
        return self._do_trigger_count()

    def errors(self) -> list[str]:
        return self._do_errors()

    def _do_disable(self) -> None:  # shutdown() of an armed controller disarms it: no stray flashes
        self._do_disarm()

    def _do_arm(self, flashes, pulse_width_us: float, base_trigger: int) -> None:
        raise NotImplementedError

    def _do_disarm(self) -> None:
        raise NotImplementedError

    def _do_poll(self, timeout_s: float):
        raise NotImplementedError

    def _do_status(self) -> dict:
        raise NotImplementedError

    def _do_trigger_count(self) -> int:
        raise NotImplementedError

    def _do_errors(self) -> list[str]:
        raise NotImplementedError
