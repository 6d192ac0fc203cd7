"""The timing breakdown of `palpsim bench palpation --breakdown` wraps and restores."""

import time

from palpsim.bench._breakdown import Breakdown


def test_breakdown_times_the_wrapped_functions_and_restores_them():
    import palpsim.bench._timing as timing_module
    from palpsim.tissue.phantom import Phantom

    orig_fn = timing_module.repeat
    orig_method = Phantom.__dict__["_result"]
    with Breakdown(("palpsim.bench._timing:repeat", "palpsim.tissue.phantom:Phantom._result")) as b:
        assert timing_module.repeat is not orig_fn
        timing_module.repeat(lambda: time.sleep(0.002), runs=3, warmup=0)
    assert timing_module.repeat is orig_fn and Phantom.__dict__["_result"] is orig_method
    assert b.calls["repeat"] == 1 and b.calls.get("Phantom._result", 0) == 0
    ms = b.per_step_ms(3)
    assert 2.0 <= ms["repeat"] < 50.0  # 3 sleeps of 2 ms over 3 "steps"
