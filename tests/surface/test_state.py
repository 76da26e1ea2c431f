"""The per-build surface state (shrinkfold/surface/state.py) is private to its thread."""

from __future__ import annotations

import threading

from shrinkfold.surface import state


def test_a_build_in_another_thread_does_not_see_or_replace_this_ones_mapping() -> None:
    state.begin(calibration="mine.toml", units="in")
    state.record("this thread's map")
    seen: dict[str, object] = {}

    def other_build() -> None:
        seen["before"] = state.current()
        state.begin(calibration=None, units="mm")
        state.record("the other thread's map")
        seen["after"] = state.current()

    worker = threading.Thread(target=other_build)
    worker.start()
    worker.join()
    assert seen == {"before": None, "after": "the other thread's map"}
    assert state.current() == "this thread's map"
    assert state.calibration_spec() == "mine.toml"
    assert state.units() == "in"
    state.begin()
    assert state.current() is None and state.units() == "mm"
