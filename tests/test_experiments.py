"""palpsim.experiments: experiments registered once; the CLI, report command, demo and the
campaign machinery find them there."""

from __future__ import annotations

import sys
import textwrap

import pytest

from palpsim import experiments as X
from palpsim.assets import campaign_root


def test_builtin_experiments_are_the_folders_and_complete():
    import pkgutil

    ex = X.experiments()
    folders = sorted(m.name for m in pkgutil.iter_modules(X.__path__) if m.ispkg)
    assert sorted(ex) == folders  # discovered by listing the folder, not by a list
    assert list(ex) == ["otte2016", "konstantinova2017", "closed_loop", "oct_palpation", "global_palpation",
                        "mesh_palpation"]
    from palpsim.campaign.trials import trial_kinds

    kinds = trial_kinds()
    for e in ex.values():
        assert e.report and e.report_kinds and e.trial_modules, e
        assert all(k in kinds for k in e.report_kinds)  # each reported kind is registered (with its params model)
        assert hasattr(e.report_module(), "write_report")
        for f in e.campaigns:
            assert (campaign_root() / f).is_file(), f
    assert X.report_for_kind("otte2016_pose_set").name == "otte2016"
    from palpsim.cli import commands
    from palpsim.report.cli import reports

    assert commands()["bench"]["grnn"][0] == "palpsim.experiments.otte2016.bench"
    assert reports()["oct_ar_palpation"] == "palpsim.experiments.oct_palpation.report"


def test_each_experiment_owns_its_code():
    """An experiment's trial kinds, report and bench commands are modules of its own package
    (a new experiment touches one folder); the old paths are the same module objects."""
    import importlib

    from palpsim.experiments import experiments

    for e in experiments().values():
        mods = [*e.trial_modules, e.report, *(m for m, _ in e.bench.values())]
        assert all(m.startswith(e.package + ".") for m in mods), (e.name, mods)
    for old, new in (("palpsim.trials.otte2016", "palpsim.experiments.otte2016.trial"),
                     ("palpsim.report.konstantinova2017", "palpsim.experiments.konstantinova2017.report"),
                     ("palpsim.bench.palpation", "palpsim.experiments.konstantinova2017.bench"),
                     ("palpsim.trials.global_palpation", "palpsim.experiments.global_palpation.trial"),
                     ("palpsim.report.global_palpation", "palpsim.experiments.global_palpation.report")):
        assert importlib.import_module(old) is importlib.import_module(new)
    from palpsim.trials.konstantinova2017 import KonstantinovaParams

    assert KonstantinovaParams.__module__ == "palpsim.experiments.konstantinova2017.trial"


def test_a_new_experiment_is_found_by_every_front_end(tmp_path, monkeypatch):
    """One package with one register_experiment call (here on sys.path, as an entry point
    or a folder under palpsim/experiments/ would be): its kind runs in campaigns, its report
    and bench command and its demo knobs appear."""
    pkg = tmp_path / "toy_exp"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(textwrap.dedent('''
        from palpsim.experiments import DemoPart, register_experiment

        DEMO = DemoPart({"small": {"toy_n": 1}, "full": {"toy_n": 3}},
                        lambda z, rec, toml: {"demo_toy": toml("demo_toy", "toy_kind", "toy", {}, {"n": [z["toy_n"]]}, rec)})
        EXPERIMENT = register_experiment(
            "toy", "a toy experiment", trial_modules=("toy_exp.trial",), report="toy_exp.report",
            report_kinds=("toy_kind",), bench={"toy": ("toy_exp.report", "toy bench")},
            demo="toy_exp:DEMO", order=99, replace=True)
    '''))
    (pkg / "trial.py").write_text(textwrap.dedent('''
        from palpsim.campaign import TrialParams, TrialResult, register_trial_kind

        class ToyParams(TrialParams):
            n: int = 1

        def run(p, rng, ctx):
            r = TrialResult()
            r.add_scalar("n", float(p.n), "1")
            return r

        register_trial_kind("toy_kind", ToyParams, run, replace=True)
    '''))
    (pkg / "report.py").write_text("def write_report(d, o):\n    return {}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    try:
        importlib.import_module("toy_exp")
        from palpsim.campaign.trials import get_trial_kind

        assert get_trial_kind("toy_kind").params_model.__name__ == "ToyParams"
        from palpsim.cli import commands
        from palpsim.demo import demo_parts, sizes
        from palpsim.report.cli import reports

        assert reports()["toy_kind"] == "toy_exp.report"
        assert commands()["bench"]["toy"] == ("toy_exp.report", "toy bench")
        assert "toy" in demo_parts() and sizes()["small"]["toy_n"] == 1
        with pytest.raises(Exception, match="report_kinds"):
            X.register_experiment("toy2", "clash", report_kinds=("toy_kind",))
    finally:
        from palpsim.campaign import trials as T

        X._EXPERIMENTS.pop("toy", None)
        T._KINDS.pop("toy_kind", None)
        for m in [m for m in sys.modules if m == "toy_exp" or m.startswith("toy_exp.")]:
            del sys.modules[m]
