"""The konstantinova2017_palpation trial kind: parameters, one short trial, the case table."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from palpsim.campaign.trials import TrialContext, get_trial_kind
from palpsim.trials.konstantinova2017 import KonstantinovaParams, run_konstantinova2017


def test_kind_registered_and_case_table():
    kind = get_trial_kind("konstantinova2017_palpation")
    p = kind.params_model.model_validate({"case": {"location": "d3", "strategy": "lateral_only"}})
    assert (p.location, p.strategy) == ("d3", "lateral_only")
    with pytest.raises(ValidationError, match="location"):
        KonstantinovaParams(location="d4")


def test_short_static_trial(tmp_path):
    from palpsim.contact_theory import dimitriadis_factor, sneddon_sphere_force
    from palpsim.materials import MATERIALS
    from palpsim.tissue.spec import konstantinova2017_phantom

    out = {}
    for loc in ("none", "d9"):
        p = KonstantinovaParams(location=loc, strategy="static", friction=0.0, static_depth_mm=2.0)
        ctx = TrialContext("t0", 0, 1, 0, None, None, tmp_path)
        out[loc] = res = run_konstantinova2017(p, np.random.default_rng(1), ctx)
        assert res.attrs["stop_reason"] == "complete"
        assert res.scalars["max_true_indentation"][0] < 2.3e-3
    # nodule-free site: the force at the true depth lies between the exact sphere x bonded-layer
    # solution for the relaxed (E) and the instantaneous (E (1 + sum g)) RTV6166 modulus
    # (measured 0.187 N between 0.173 and 0.216 N at 2.10 mm)
    s = {k: v[0] for k, v in out["none"].scalars.items()}
    m, ph = MATERIALS["rtv6166"], konstantinova2017_phantom()
    d, R = s["max_true_indentation"], 4e-3
    lo, hi = (float(np.ravel(sneddon_sphere_force(E, m.nu, R, d) * dimitriadis_factor(R, d, ph.thickness))[0])
              for E in (m.E, m.E_instant))
    assert 0.97 * lo < s["max_true_force"] < 1.03 * hi, (lo, s["max_true_force"], hi)
    # the 9 mm RTV615 nodule 5 mm below stiffens the site (measured E_static 22.0 vs 18.2 kPa)
    assert out["d9"].scalars["E_static"][0] > 1.1 * s["E_static"]
    assert "ground_truth/force" in res.arrays and "ft/nano17/force" in res.arrays
