"""benchmarks/run.py: campaign_speedup_2_workers comes from a campaign of at least 20 s on one
worker, whatever a case costs (the campaigns' wall times are faked here: no mission is flown)."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def bench(monkeypatch):
    spec = importlib.util.spec_from_file_location("orbitgrasp_benchmarks_run", ROOT / "benchmarks" / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.setattr(mod, "_warm", lambda ex, workers: None)
    return mod


def _fake(per_case_s: float, slow_down_after_probe: float = 1.0, calls=None):
    """A _timed_campaign whose wall time is cases x per_case_s (the probe at full cost; later
    1-worker runs times ``slow_down_after_probe``: a case that turns out cheaper than its probe)."""

    def timed(tmp, tag, text, executor):
        n = len(re.search(r"gain_scale = \[(.*)\]", text).group(1).split(","))
        wall = n * per_case_s * (1.0 if tag == "probe" else slow_down_after_probe)
        if tag.startswith("c2"):
            wall /= 2
        if calls is not None:
            calls.append((tag, n, wall))
        return wall

    return timed


@pytest.mark.parametrize("per_case_s", [0.05, 0.6, 3.0, 40.0])
def test_the_one_worker_campaign_lasts_at_least_20_s(bench, monkeypatch, tmp_path, per_case_s):
    calls = []
    monkeypatch.setattr(bench, "_timed_campaign", _fake(per_case_s, calls=calls))
    r = bench.bench_campaign(tmp_path)
    assert r["wall_1_worker_s"] >= 20.0 and r["min_wall_1_worker_s"] == 20.0
    assert r["cases"] >= 8 and r["cases"] % 2 == 0
    assert r["speedup"] == pytest.approx(r["wall_1_worker_s"] / r["wall_2_workers_s"])
    two = [c for c in calls if c[0] == "c2"]
    assert len(two) == 1 and two[0][1] == r["cases"]  # the 2-worker campaign runs the same cases


def test_a_campaign_that_came_out_short_is_run_again_larger(bench, monkeypatch, tmp_path):
    calls = []
    # cases cost a fifth of what the probe said: the first 1-worker campaign is too short
    monkeypatch.setattr(bench, "_timed_campaign", _fake(1.0, slow_down_after_probe=0.2, calls=calls))
    r = bench.bench_campaign(tmp_path)
    ones = [c for c in calls if c[0].startswith("c1-")]
    assert len(ones) >= 2 and ones[0][2] < 20.0 and ones[-1][2] >= 20.0 and ones[-1][1] > ones[0][1]
    assert r["wall_1_worker_s"] == ones[-1][2] and r["cases"] == ones[-1][1]


def test_a_campaign_that_never_reaches_20_s_is_an_error(bench, monkeypatch, tmp_path):
    monkeypatch.setattr(bench, "_timed_campaign", lambda tmp, tag, text, ex: 1.0)  # however many cases
    with pytest.raises(RuntimeError, match="below 20 s"):
        bench.bench_campaign(tmp_path)


def test_scenario_filter_runs_only_the_named_scenarios(bench, monkeypatch):
    """--scenario NAME: only those shipped scenarios are flown (each with its load average); an
    unknown name is a one-line error (missions faked: none is flown)."""
    flown = []

    def fake_mission(sc, duration, loop="auto"):
        flown.append(sc.spec.name)
        return {"sim_s": 1.0, "wall_s": 0.1, "realtime_factor": 10.0, "cpu_s": 0.1, "cpu_realtime_factor": 10.0}

    monkeypatch.setattr(bench, "bench_mission", fake_mission)
    runs = bench.bench_scenarios(False, ["hard/noise", "sim"])
    assert sorted(runs) == ["hard/noise", "sim"] and len(flown) == 2
    assert all(len(r["load_average_before_after"]) == 2 for r in runs.values())
    with pytest.raises(SystemExit, match="no shipped scenario hard/nope"):
        bench.bench_scenarios(False, ["hard/nope"])
