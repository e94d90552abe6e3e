"""Checks shared by the device tests and the fault tests (not used at run time).

:func:`check_run` verifies a simulated run folder against its plan: every record's images exist,
each frame's two images are the views of the *same* flash (re-rendered from the recorded true
angle with the stand-in renderer, they must match exactly: a mispaired frame cannot), each
recorded encoder position is within ``max_count_error`` counts of its plan slot, and no plan slot
or trigger index appears twice.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from strobostereo.io.images import read_image
from strobostereo.io.runstore import read_manifest


def check_run(root, renderer=None, max_count_error: int = 1) -> dict:
    root = Path(root)
    m = read_manifest(root)
    cpr = int(m.plan["counts_per_rev"])
    plan = {int(f["index"]): f for f in m.plan["frames"]}
    slots, trig = [], []
    worst = 0
    for rec in m.frames:
        d = rec.model_dump()
        slot = plan[int(d["plan_index"])]
        got = int(d["revolution"]) * cpr + int(rec.encoder_count)
        want = int(slot["revolution"]) * cpr + int(slot["encoder_count"])
        worst = max(worst, abs(got - want))
        assert abs(got - want) <= max_count_error, f"trigger {rec.trigger_index}: count {got} vs plan {want}"
        assert abs(rec.angle_deg - 360.0 * rec.encoder_count / cpr) < 1e-9
        left, right = read_image(root / rec.left), read_image(root / rec.right)
        if renderer is not None:
            a = float(d["true_angle_deg"])
            assert np.array_equal(left, renderer("left", a, 0.0, 0)), f"left of trigger {rec.trigger_index} mispaired"
            assert np.array_equal(right, renderer("right", a, 0.0, 0)), f"right of trigger {rec.trigger_index} mispaired"
        slots.append(int(d["plan_index"]))
        trig.append(rec.trigger_index)
    assert len(set(slots)) == len(slots), "a plan slot was recorded twice"
    assert len(set(trig)) == len(trig), "a trigger index was recorded twice"
    return {"frames": len(slots), "slots": set(slots), "max_count_error": worst, "complete": m.complete}
