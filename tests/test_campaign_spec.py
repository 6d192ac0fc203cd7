"""Campaign files: validation errors name the field, the value and what is allowed; seeds by identity."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from palpsim.campaign import CampaignConfigError, load_campaign
from palpsim.campaign.spec import campaign_from_dict
from palpsim.cli import main

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "examples" / "campaigns" / "smoke.toml"

GOOD = """
name = "t"
seed = 7
trial = "hertz_analytic"
repetitions = 2
[base]
n_steps = 50
[sweep]
E_kpa = [18.1, 38.0, 82.7]
depth_mm = [1.0, 2.0]
"""


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def errors_of(tmp_path, text) -> list[str]:
    with pytest.raises(CampaignConfigError) as ei:
        load_campaign(write(tmp_path, text))
    return [str(i) for i in ei.value.issues]


def test_smoke_example_is_valid():
    c = load_campaign(SMOKE)
    assert len(c.trials) == 3 * 2 * 2
    assert len({t.seed for t in c.trials}) == len(c.trials)
    assert len({t.trial_id for t in c.trials}) == len(c.trials)


def test_seed_depends_on_identity_not_position(tmp_path):
    a = load_campaign(write(tmp_path, GOOD, "a.toml"))
    # other order, one more value, and 38 written as an integer: same trials, same seeds
    b = load_campaign(write(tmp_path, GOOD.replace("[18.1, 38.0, 82.7]", "[82.7, 50.0, 38, 18.1]"), "b.toml"))
    seeds_a = {(t.params["E_kpa"], t.params["depth_mm"], t.repetition): (t.trial_id, t.seed) for t in a.trials}
    seeds_b = {(float(t.params["E_kpa"]), t.params["depth_mm"], t.repetition): (t.trial_id, t.seed) for t in b.trials}
    for k, v in seeds_a.items():
        assert seeds_b[k] == v
    c = load_campaign(write(tmp_path, GOOD.replace("seed = 7", "seed = 8"), "c.toml"))
    assert not {t.seed for t in c.trials} & {t.seed for t in a.trials}


def test_wrong_type(tmp_path):
    errs = errors_of(tmp_path, GOOD.replace("[18.1, 38.0, 82.7]", '[18.1, "soft", 82.7]').replace("n_steps = 50", "n_steps = 5.5"))
    assert any(e.startswith("sweep.E_kpa[1] = 'soft': allowed a valid number") for e in errs), errs
    assert any(e.startswith("base.n_steps = 5.5: allowed a valid integer") for e in errs), errs


def test_out_of_range(tmp_path):
    errs = errors_of(tmp_path, GOOD.replace("[18.1, 38.0, 82.7]", "[18.1, 38.0, -5]").replace("seed = 7", "seed = -1"))
    assert "seed = -1: allowed >= 0" in errs
    errs = errors_of(tmp_path, GOOD.replace("[18.1, 38.0, 82.7]", "[18.1, 38.0, -5]"))
    assert errs == ["sweep.E_kpa[2] = -5: allowed > 0"]
    errs = errors_of(tmp_path, GOOD.replace("depth_mm = [1.0, 2.0]", "depth_mm = [1.0, 25.0]"))
    assert errs == ["sweep.depth_mm[1] = 25.0: allowed < thickness_mm = 20"]


def test_unknown_keys_list_the_known_ones(tmp_path):
    errs = errors_of(tmp_path, GOOD + "\n[record]\noct_volume = true\n")
    assert len(errs) == 1 and errs[0].startswith("record.oct_volume = True: allowed no unknown keys; known keys: ft, poses")
    assert "oct_volumes" in errs[0]
    errs = errors_of(tmp_path, GOOD.replace("n_steps = 50", "n_steps = 50\nradius = 4"))
    assert errs[0].startswith("base.radius = 4: allowed no unknown keys; known keys: E_kpa, nu, radius_mm")
    errs = errors_of(tmp_path, GOOD.replace("seed = 7", "seed = 7\nworkers = 3"))
    assert errs[0].startswith("workers = 3: allowed no unknown keys")
    errs = errors_of(tmp_path, GOOD.replace("depth_mm = [1.0, 2.0]", "depht_mm = [1.0, 2.0]"))
    assert errs[0].startswith("sweep.depht_mm[0] = 1.0: allowed no unknown keys")


def test_missing_and_bad_values(tmp_path):
    errs = errors_of(tmp_path, GOOD.replace("E_kpa = [18.1, 38.0, 82.7]", ""))
    assert errs == ["base.E_kpa: missing; allowed a value (required); set it in [base] or [sweep]"]
    errs = errors_of(tmp_path, GOOD.replace('trial = "hertz_analytic"', 'trial = "fem"'))
    assert errs[0].startswith("trial = 'fem': allowed a registered trial kind: ") and "hertz_analytic" in errs[0]
    errs = errors_of(tmp_path, GOOD.replace("depth_mm = [1.0, 2.0]", "depth_mm = 2.0"))
    assert errs == ["sweep.depth_mm = 2.0: allowed a non-empty list of values (an array in TOML)"]
    errs = errors_of(tmp_path, GOOD.replace("[1.0, 2.0]", "[1.0, 1.0]"))
    assert "distinct trials" in errs[0] and errs[0].startswith("sweep.E_kpa[0], sweep.depth_mm[1]")


def test_missing_files(tmp_path):
    errs = errors_of(tmp_path, GOOD.replace("n_steps = 50", 'n_steps = 50\ntrajectory = "profiles/press.csv"'))
    assert len(errs) == 1 and errs[0].startswith("base.trajectory = 'profiles/press.csv': allowed an existing file")
    assert str(tmp_path / "profiles" / "press.csv") in errs[0]
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "press.csv").write_text("t_s,depth_mm\n0,0\n1,1.5\n2,0.5\n")
    c = load_campaign(write(tmp_path, GOOD.replace("n_steps = 50", 'n_steps = 50\ntrajectory = "profiles/press.csv"')))
    assert c.trials[0].params["trajectory"] == "profiles/press.csv"  # kept as written: seeds do not depend on the folder
    with pytest.raises(CampaignConfigError) as ei:
        load_campaign(tmp_path / "nope.toml")
    assert str(ei.value.issues[0]).startswith("FILE = ")
    with pytest.raises(CampaignConfigError) as ei:
        load_campaign(write(tmp_path, "name = 'x'\nseed = \n"))
    assert "valid TOML" in str(ei.value)


def test_custom_kind_registration(tmp_path):
    from pydantic import Field

    from palpsim.campaign import TrialParams, TrialResult, register_trial_kind

    class P(TrialParams):
        gain: float = Field(gt=0)

    def run(p, rng, ctx):
        r = TrialResult()
        r.add("controller/u", rng.normal(size=3) * p.gain, "N")
        return r

    register_trial_kind("test_custom", P, run, estimate_s=0.5)
    c = campaign_from_dict({"name": "x", "seed": 1, "trial": "test_custom", "sweep": {"gain": [1.0, 2.0]}})
    assert [t.params for t in c.trials] == [{"gain": 1.0}, {"gain": 2.0}]
    with pytest.raises(CampaignConfigError) as ei:
        campaign_from_dict({"name": "x", "seed": 1, "trial": "test_custom", "base": {"gain": 0.0}})
    assert str(ei.value.issues[0]) == "base.gain = 0.0: allowed > 0"


def test_cli_errors_without_traceback(tmp_path, capsys):
    bad = write(tmp_path, GOOD.replace("[18.1, 38.0, 82.7]", "[18.1, 38.0, -5]"))
    assert main(["campaign", "validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "sweep.E_kpa[2] = -5: allowed > 0" in err and "Traceback" not in err
    assert main(["campaign", "plan", str(tmp_path / "missing.toml")]) == 2
    assert "not found" in capsys.readouterr().err
    good = write(tmp_path, GOOD, "good.toml")
    assert main(["campaign", "plan", str(good)]) == 0
    out = capsys.readouterr().out
    assert "12 trials" in out and "estimated CPU time" in out and "disk" in out
    # and through the installed entry point, in a fresh process
    r = subprocess.run([sys.executable, "-m", "palpsim.cli", "campaign", "validate", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "sweep.E_kpa[2]" in r.stderr and "Traceback" not in r.stderr
