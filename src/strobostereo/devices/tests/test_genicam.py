"""SFNC trigger configuration on a node-map double (viky.cti has no trigger features)."""

from __future__ import annotations

import pytest

from strobostereo.devices.genicam import configure_sfnc_trigger
from strobostereo.devices.protocols import DeviceError


class Node:
    def __init__(self, log, name, value=None):
        self._log, self._name, self._value = log, name, value

    @property
    def value(self):
        return self._value

    @value.setter
    def value(self, v):
        self._log.append((self._name, v))
        self._value = v


class NodeMap:
    def __init__(self, names):
        self.log = []
        for n in names:
            setattr(self, n, Node(self.log, n))


SFNC = ["TriggerSelector", "TriggerMode", "TriggerSource", "TriggerActivation", "LineSelector", "LineMode",
        "ExposureTime"]


def test_hardware_trigger_writes_sfnc_features_in_order():
    nm = NodeMap(SFNC)
    done = configure_sfnc_trigger(nm, exposure_us=250.0, source="Line1")
    assert nm.log == [("LineSelector", "Line1"), ("LineMode", "Input"), ("TriggerSelector", "FrameStart"),
                      ("TriggerMode", "On"), ("TriggerSource", "Line1"), ("TriggerActivation", "RisingEdge"),
                      ("ExposureTime", 250.0)]
    assert done["trigger_counter"] == "block_id"


def test_trigger_counter_chunk_used_when_present():
    nm = NodeMap(SFNC + ["CounterSelector", "CounterEventSource", "CounterResetSource", "ChunkModeActive",
                         "ChunkSelector", "ChunkEnable"])
    done = configure_sfnc_trigger(nm, exposure_us=100.0, source="Line2")
    assert done["trigger_counter"] == "chunk"
    assert ("CounterEventSource", "Line2") in nm.log and ("ChunkSelector", "CounterValue") in nm.log


def test_old_gige_exposure_feature_name():
    nm = NodeMap([n for n in SFNC if n != "ExposureTime"] + ["ExposureTimeAbs"])
    assert configure_sfnc_trigger(nm, exposure_us=80.0)["ExposureTimeAbs"] == 80.0


def test_missing_trigger_features_are_named():
    nm = NodeMap(["ExposureTime", "TriggerMode"])
    with pytest.raises(DeviceError, match="TriggerSelector, TriggerSource"):
        configure_sfnc_trigger(nm, exposure_us=100.0)


def test_free_run_turns_trigger_off():
    nm = NodeMap(SFNC)
    configure_sfnc_trigger(nm, exposure_us=100.0, hardware_trigger=False)
    assert ("TriggerMode", "Off") in nm.log


def test_viky_refuses_hardware_trigger_with_a_clear_error():
    harvesters = pytest.importorskip("harvesters.core", reason="harvesters not installed: pip install -e '.[genicam]'")
    from strobostereo.devices.genicam import HarvestersCamera, open_harvester, viky_cti

    if viky_cti() is None:
        pytest.skip("viky.cti not installed: pip install -e '.[genicam]'")
    h = open_harvester(viky_cti())
    try:
        cam = HarvestersCamera("left", h)
        with pytest.raises(DeviceError, match="cannot be hardware-triggered"):
            cam.configure(exposure_us=100)
        cam.close()
    finally:
        h.reset()
