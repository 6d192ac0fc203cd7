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


def test_bench_contact_repeats_report_the_median_of_the_runs(capsys):
    import argparse
    import json

    import pytest

    from palpsim.bench import contact
    from palpsim.errors import ConfigError

    p = argparse.ArgumentParser()
    contact.add_arguments(p)
    args = p.parse_args(["--json", "--steps", "10", "--repeats", "3", "--mesh-size-mm", "3"])
    assert contact.run(args) == 0
    o = json.loads(capsys.readouterr().out)
    runs = o["median_step_s_runs"]
    assert o["runs"] == 3 and len(runs) == 3 and o["steps"] == 10
    assert o["median_step_s"] == sorted(runs)[1] and o["median_step_s_best"] == min(runs)
    assert o["spread"] == pytest.approx((max(runs) - min(runs)) / sorted(runs)[1])
    assert o["mean_active_nodes"] > 0 and o["lateral_force_range_N"][0] < o["lateral_force_range_N"][1]
    with pytest.raises(ConfigError, match="--repeats"):
        contact.run(p.parse_args(["--repeats", "0"]))
