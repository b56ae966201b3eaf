"""Offline identification of the reference traces (MATH.md §8) and settings from hil.toml."""

import copy
import csv
import json
import tomllib

import numpy as np
import pytest

from controller.identify import IdentifySettings, identify
from tests.conftest import DATA, REPO

ROOT = REPO
TRUTHS = json.loads((DATA / "truths.json").read_text())
CFG = tomllib.loads((ROOT / "hil.toml").read_text())
# keys not (yet) in hil.toml are passed explicitly; the reference traces are FOH-held
EXTRA = {"onset_threshold_lsb": 3.5, "frequency_start": "onset", "input_hold": "foh"}


def settings(**kw) -> IdentifySettings:
    return IdentifySettings.from_config(CFG, **{**EXTRA, **kw})


def load(name: str) -> list[np.ndarray]:
    with open(DATA / f"{name}.csv") as f:
        rows = list(csv.DictReader(f))
    return [np.array([float(r[c]) for r in rows]) for c in ("t", "theta_ref", "theta_m", "gauge")]


def rel(result: dict, key: str, truth: dict) -> float:
    return abs(result[key]["value"] / truth[key] - 1)


@pytest.mark.parametrize(("name", "lock_window"), [("nominal-noisefree", (0.45, 0.55)),
                                                   ("nominal-noise1pct", (0.45, 0.70))])
def test_identifies_true_delay_traces(name: str, lock_window: tuple[float, float]) -> None:
    truth = TRUTHS[name]
    res = identify(*load(name), settings())
    onset = res["onset_s"]
    assert onset == pytest.approx(truth["onset_s"])
    assert rel(res, "omega", truth) < 2e-3
    assert rel(res, "k", truth) < 5e-3
    assert lock_window[0] <= res["omega"]["converged_at"] - onset <= lock_window[1]
    assert res["k"]["converged_at"] == res["omega"]["converged_at"]
    assert rel(res, "tau", truth) < 1e-3
    assert rel(res, "mu", truth) < 1e-2
    assert 0.2 <= res["tau"]["converged_at"] - onset <= 0.3
    # what a fit costs is a figure of benchmarks/estimator_costs.py, not a bound of a test
    assert res["fit_cost_s"], "each delay fit's duration is recorded"


def test_pade_method_on_the_pade_plant() -> None:
    truth = TRUTHS["nominal-pade-plant"]
    res = identify(*load("nominal-pade-plant"), settings(delay_method="pade"))
    assert rel(res, "tau", truth) < 1e-2
    assert rel(res, "mu", truth) < 1e-2
    assert rel(res, "omega", truth) < 2e-3


def test_frequency_start_at_trace_start_locks_sooner() -> None:
    truth = TRUTHS["nominal-noisefree"]
    data = load("nominal-noisefree")
    at_onset = identify(*data, settings())
    at_start = identify(*data, settings(frequency_start="start"))
    assert at_start["omega"]["converged_at"] < at_onset["omega"]["converged_at"]
    assert rel(at_start, "omega", truth) < 2e-3


def test_history_is_per_sample() -> None:
    data = load("nominal-noisefree")
    res = identify(*data, settings())
    hist = res["history"]
    n = len(data[0])
    for key in ("t", "omega", "k", "omega_valid", "omega_ratio", "tau", "mu", "tau_valid",
                "tau_ratio"):
        assert len(hist[key]) == n
    i_lock = int(np.searchsorted(hist["t"], res["omega"]["converged_at"]))
    assert hist["omega_ratio"][i_lock] <= 1e-3 < np.nanmin(hist["omega_ratio"][:i_lock])
    assert hist["omega"][i_lock] == res["omega"]["value"]
    assert not hist["tau_valid"][hist["t"] < res["onset_s"]].any()


def test_no_motion_means_no_lock() -> None:
    t = np.arange(500) * 0.002
    res = identify(t, np.zeros_like(t), np.zeros_like(t), np.full_like(t, 0.05), settings())
    for key in ("omega", "k", "tau", "mu"):
        assert res[key] == {"value": None, "converged_at": None}
    assert res["onset_s"] is None


def test_settings_from_hil_toml() -> None:
    s = settings()
    assert s.tau_max_s == CFG["estimator"]["tau_max_s"]
    assert s.fit_every_ticks == CFG["estimator"]["fit_every_ticks"]
    assert s.tau_sentinel.every_ticks == CFG["sentinel"]["tau"]["every_ticks"]
    assert s.omega_sentinel.lambda1 == CFG["sentinel"]["omega"]["lambda1"]
    assert s.onset_threshold_rad == pytest.approx(3.5 * CFG["encoder"]["lsb_rad"])
    assert s.ts_s == pytest.approx(0.002)


def test_missing_key_names_its_path() -> None:
    cfg = copy.deepcopy(CFG)
    cfg["estimator"].pop("onset_threshold_lsb", None)
    with pytest.raises(KeyError, match="estimator.onset_threshold_lsb"):
        IdentifySettings.from_config(cfg, frequency_start="onset", input_hold="foh")
    with pytest.raises(ValueError, match="frequency_start"):
        settings(frequency_start="later")
