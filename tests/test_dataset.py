"""palpsim.campaign.Dataset.from_campaign: the one loader of campaign results."""

from __future__ import annotations

import numpy as np
import pytest

from palpsim.campaign import Dataset, TrialResult
from palpsim.campaign.store import write_trial
from palpsim.errors import ConfigError


def _trial(d, name, params, status="ok", kind="otte2016_pose_set"):
    res = TrialResult()
    res.add("ft/nano43/force_magnitude", np.arange(3.0), "N")
    meta = {"trial_id": name, "kind": kind, "status": status, "params": params}
    write_trial(d / "trials" / f"{name}.h5", meta, res if status == "ok" else None)


def test_params_revalidated_with_defaults_and_order(tmp_path):
    (tmp_path / "trials").mkdir()
    _trial(tmp_path, "tb", {"E_kpa": 38.0, "trajectory": "left", "set_index": 3})
    _trial(tmp_path, "ta", {"case": {"trajectory": "forward5", "set_index": 1}, "E_kpa": 18.1})
    _trial(tmp_path, "tc", {"E_kpa": 40.0, "trajectory": "left"}, status="failed")
    ds = Dataset.from_campaign(tmp_path)
    assert [t.trial_id for t in ds] == ["ta", "tb", "tc"]  # file-name order, failed trials kept
    a, b, c = ds.trials
    assert a.model.trajectory == "forward5" and a.model.set_index == 1  # the case axis merged by the kind's model
    assert b.model.step_mm == 0.1 and b.model.oct == "telesto"  # the kind's defaults filled in
    assert c.model is None and "E_kpa" in c.validation_error  # a failed trial's bad params: kept, with the reason
    assert [t.trial_id for t in ds.ok()] == ["ta", "tb"]
    np.testing.assert_array_equal(a.arrays["ft/nano43/force_magnitude"], np.arange(3.0))
    assert len(Dataset.from_campaign(tmp_path, kind="closed_loop_indentation")) == 0


def test_invalid_params_of_an_ok_trial_name_the_trial_and_field(tmp_path):
    (tmp_path / "trials").mkdir()
    _trial(tmp_path, "t0", {"E_kpa": 38.0, "trajectory": "left", "set_index": 12})
    with pytest.raises(ConfigError, match="t0.h5: params.*set_index"):
        Dataset.from_campaign(tmp_path)
    with pytest.raises(ConfigError, match="campaign"):
        Dataset.from_campaign(tmp_path / "nope")
