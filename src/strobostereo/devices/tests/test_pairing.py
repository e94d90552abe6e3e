"""Trigger pairing: by count, checked by timestamp (docs/devices.md §Pairing)."""

from __future__ import annotations

import numpy as np

from strobostereo.devices.pairing import TriggerPairer
from strobostereo.devices.protocols import CameraFrame, FireEvent

IMG = np.zeros((2, 2), np.uint8)
OFF = {"left": 100.0, "right": -3.0}  # camera clock − controller clock, unknown to the pairer


def fires(n, base=0, dt=0.05):
    return [FireEvent(base + k, k, 0, 10 * k, 1.0 + dt * k) for k in range(n)]


def frame(cam, counter, t_ctrl, ts=True):
    return CameraFrame(IMG, counter, (t_ctrl + OFF[cam]) if ts else None)


def run(p, evs, frames):
    for e in evs:
        p.add_fire(e)
    for cam, f in frames:
        p.add_frame(cam, f)
    pairs = p.pop_pairs()
    p.finish()
    return pairs + p.pop_pairs()


def test_clean_run_pairs_every_trigger_even_out_of_arrival_order():
    evs = fires(5, base=10)
    frames = [("right", frame("right", k, e.time_s)) for k, e in enumerate(evs)]
    frames += [("left", frame("left", k, e.time_s)) for k, e in enumerate(evs)]  # left arrives late
    p = TriggerPairer(base_trigger=10)
    pairs = run(p, evs, frames)
    assert [f.trigger_index for f, _ in pairs] == [10, 11, 12, 13, 14]
    for fire, fr in pairs:
        assert fr["left"].trigger_counter == fr["right"].trigger_counter == fire.trigger_index - 10
    assert p.events == []


def test_dropped_trigger_in_one_camera_is_reported_not_mispaired():
    evs = fires(6)
    frames = [("left", frame("left", k, e.time_s)) for k, e in enumerate(evs)]
    frames += [("right", frame("right", k, e.time_s)) for k, e in enumerate(evs) if k != 3]
    p = TriggerPairer()
    pairs = run(p, evs, frames)
    assert [f.trigger_index for f, _ in pairs] == [0, 1, 2, 4, 5]
    assert [(e["kind"], e["trigger_index"], e["cameras"]) for e in p.events] == [("dropped_trigger", 3, ["right"])]


def test_spurious_edge_in_one_camera_is_rejected_and_later_counts_realigned():
    evs = fires(6)
    right = []
    c = 0
    for k, e in enumerate(evs):
        right.append(("right", frame("right", c, e.time_s)))
        c += 1
        if k == 2:  # a bounce 3 ms after trigger 2: one more edge counted by the right camera only
            right.append(("right", frame("right", c, e.time_s + 3e-3)))
            c += 1
    left = [("left", frame("left", k, e.time_s)) for k, e in enumerate(evs)]
    p = TriggerPairer()
    pairs = run(p, evs, left + right)
    assert [f.trigger_index for f, _ in pairs] == list(range(6))
    for fire, fr in pairs:  # every pair is of one flash: both timestamps map to the fire time
        assert abs(fr["right"].timestamp_s - OFF["right"] - fire.time_s) < 1e-9
        assert abs(fr["left"].timestamp_s - OFF["left"] - fire.time_s) < 1e-9
    dup = [e for e in p.events if e["kind"] == "duplicated_trigger"]
    assert len(dup) == 1 and dup[0]["camera"] == "right" and dup[0]["camera_counter"] == 3


def test_counter_slip_is_realigned_by_timestamp():
    evs = fires(5)
    left = [("left", frame("left", k, e.time_s)) for k, e in enumerate(evs)]
    # the right camera lost one edge from its counter (counted 3 for trigger 4) but exposed it
    right = [("right", frame("right", k if k < 4 else 3, e.time_s)) for k, e in enumerate(evs) if k != 3]
    p = TriggerPairer()
    pairs = run(p, evs, left + right)
    assert [f.trigger_index for f, _ in pairs] == [0, 1, 2, 4]
    kinds = sorted(e["kind"] for e in p.events)
    assert kinds == ["dropped_trigger", "trigger_counter_slip"]


def test_controller_reporting_one_trigger_twice_is_recorded():
    evs = fires(3)
    p = TriggerPairer()
    p.add_fire(evs[0])
    p.add_fire(evs[0])
    assert p.events[0]["kind"] == "duplicated_trigger" and p.events[0]["source"] == "controller"


def test_cameras_without_timestamps_pair_by_count():
    evs = fires(3)
    frames = [(c, frame(c, k, e.time_s, ts=False)) for c in ("left", "right") for k, e in enumerate(evs)]
    p = TriggerPairer()
    pairs = run(p, evs, frames)
    assert len(pairs) == 3 and p.timestamp_check == {"left": False, "right": False}


def test_frame_waits_for_its_fire_event():
    evs = fires(2)
    p = TriggerPairer()
    p.add_fire(evs[0])
    p.add_frame("left", frame("left", 0, evs[0].time_s))
    p.add_frame("right", frame("right", 0, evs[0].time_s))
    p.add_frame("left", frame("left", 1, evs[1].time_s))  # its FIRE has not arrived yet
    p.add_frame("right", frame("right", 1, evs[1].time_s))
    assert [f.trigger_index for f, _ in p.pop_pairs()] == [0]
    assert not p.settled()
    p.add_fire(evs[1])
    assert [f.trigger_index for f, _ in p.pop_pairs()] == [1] and p.events == []
