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
