"""The campaign's uncertainty sampler and resume, pinned (issue 20): the samples cover their
bounds, the perturbed client is the hand-computed one, and a resumed campaign runs exactly the
cases that have no valid result file."""

from __future__ import annotations

import json
from concurrent.futures import Executor, Future

import numpy as np
import pytest

import orbitgrasp.studies.campaign as campaign
from orbitgrasp.studies.campaign import case_id, cases, finished_rows, load_campaign, perturbed_client, run_campaign

CAMPAIGN = """
name = "spread"
scenario = "sim"
duration_s = 0.3
[vary]
gain_scale = [1.0]
[vary.client_uncertainty]
samples = {samples}
max_relative = {a}
seed = 11
"""


def _campaign(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return load_campaign(p)


@pytest.mark.parametrize("a", [0.2, 0.05])
def test_every_component_of_the_sampled_errors_spreads_over_its_bound(tmp_path, a):
    cs = cases(_campaign(tmp_path, CAMPAIGN.format(samples=300, a=a)))
    assert len(cs) == 300 and [c["sample"] for c in cs] == list(range(300))
    X = np.array([[c["mass_rel"], *c["inertia_rel"], *c["com_rel"]] for c in cs])
    assert X.shape == (300, 7)
    assert np.all(np.abs(X) <= a)
    # each of the 7 components reaches beyond 90 % of the bound, on both sides
    assert np.all(X.max(axis=0) > 0.9 * a) and np.all(X.min(axis=0) < -0.9 * a), (X.min(axis=0), X.max(axis=0))
    # uniform: about a / sqrt(3) standard deviation, mean about zero; components independent
    np.testing.assert_allclose(X.std(axis=0), a / np.sqrt(3), rtol=0.15)
    assert np.all(np.abs(X.mean(axis=0)) < 0.2 * a)
    C = np.corrcoef(X.T)
    assert np.abs(C - np.eye(7)).max() < 0.25


def test_samples_are_seeded_and_ids_stable(tmp_path):
    c = _campaign(tmp_path, CAMPAIGN.format(samples=3, a=0.2))
    a, b = cases(c), cases(c)
    assert a == b
    other = _campaign(tmp_path, CAMPAIGN.format(samples=3, a=0.2).replace("seed = 11", "seed = 12"))
    assert cases(other)[0]["mass_rel"] != a[0]["mass_rel"]
    assert a[1]["id"].startswith("unified-g1.00-s001-") and len(a[1]["id"].split("-")[-1]) == 10
    assert len({p["id"] for p in a}) == 3
    # the id depends on the parameters and on the base (scenario, overrides, duration)
    p = {k: v for k, v in a[0].items() if k != "id"}
    assert case_id(p, "x") != case_id(p, "y") and case_id(p, "x") == case_id(dict(p, id="ignored"), "x")
    assert case_id({**p, "mass_rel": 0.0}, "x") != case_id(p, "x")
    assert case_id(p) == case_id(p, "")
    # the id does not depend on the order of the keys (of the case, or of the file's overrides)
    assert case_id(dict(reversed(list(p.items()))), "x") == case_id(p, "x")
    one = _campaign(tmp_path, CAMPAIGN.format(samples=1, a=0.2) + "[overrides.qp]\nforce = false\ntorque = true\n")
    two = _campaign(tmp_path, CAMPAIGN.format(samples=1, a=0.2) + "[overrides.qp]\ntorque = true\nforce = false\n")
    assert cases(one)[0]["id"] == cases(two)[0]["id"] != a[0]["id"]
    # seeded: the k-th sample is the k-th draw of 7 from the campaign's seed
    d = np.random.default_rng(11).uniform(-0.2, 0.2, size=(3, 7))
    np.testing.assert_array_equal([[q["mass_rel"], *q["inertia_rel"], *q["com_rel"]] for q in a], d)
    longer = _campaign(tmp_path, CAMPAIGN.format(samples=3, a=0.2).replace("duration_s = 0.3", "duration_s = 0.4"))
    assert {q["id"] for q in cases(longer)}.isdisjoint(q["id"] for q in a)


def test_the_grid_of_cases(tmp_path):
    text = """
name = "grid"
scenario = "sim"
[vary]
variant = ["unified", "no-force-qp"]
gain_scale = [0.5, 1]
client_spin_rate_deg_s = [1.0, 3.0]
client_spin_axis = [[0.0, 0.0, 1.0]]
"""
    cs = cases(_campaign(tmp_path, text))
    assert len(cs) == 8 and len({c["id"] for c in cs}) == 8
    assert [(c["variant"], c["gain_scale"], c["client_spin_rate_deg_s"]) for c in cs[:3]] == [
        ("unified", 0.5, 1.0), ("unified", 0.5, 3.0), ("unified", 1.0, 1.0)]
    assert all(c["client_spin_axis"] == [0.0, 0.0, 1.0] for c in cs)
    assert isinstance(cs[2]["gain_scale"], float) and "sample" not in cs[0] and "mass_rel" not in cs[0]
    assert cs[0]["id"].startswith("unified-g0.50-")


def test_perturbed_client_is_the_hand_computed_body(sim):
    c = sim.client
    p = {"mass_rel": 0.1, "inertia_rel": [0.2, -0.1, 0.05], "com_rel": [0.01, -0.02, 0.03]}
    out = perturbed_client(c, p)
    lever = np.linalg.norm(c.grasp_translation)
    assert lever > 1e-3
    assert out.body.mass == pytest.approx(1.1 * c.body.mass, rel=1e-14)
    np.testing.assert_allclose(out.body.com, c.body.com + np.array([0.01, -0.02, 0.03]) * lever, rtol=1e-14, atol=1e-15)
    I0 = np.diag(c.body.inertia)
    np.testing.assert_allclose(np.diag(out.body.inertia), I0 * np.array([1.2, 0.9, 1.05]), rtol=1e-14)
    # the grasp frame and the shape are the nominal ones; without a sample, the client itself
    np.testing.assert_array_equal(out.grasp_translation, c.grasp_translation)
    assert perturbed_client(c, {"variant": "unified"}) is c
    # a full inertia: the products of inertia scale with sqrt((1 + d_i)(1 + d_j))
    from orbitgrasp.model.description import ClientDescription, RigidBody
    I = np.array([[2.0, 0.1, 0.0], [0.1, 3.0, -0.2], [0.0, -0.2, 4.0]])
    full = ClientDescription(RigidBody(10.0, np.zeros(3), I), np.eye(3), np.zeros(3))
    q = perturbed_client(full, p)
    s = np.sqrt(np.array([1.2, 0.9, 1.05]))
    np.testing.assert_allclose(q.body.inertia, I * np.outer(s, s), rtol=1e-14)
    # the lever has a floor of 1 mm (a grasp frame at the CoM)
    np.testing.assert_allclose(q.body.com, np.array([0.01, -0.02, 0.03]) * 1e-3, rtol=1e-14)
    from orbitgrasp.errors import DescriptionError
    with pytest.raises(DescriptionError, match=r"^perturbed client \(an inertia sample that no rigid body has\)"):
        perturbed_client(full, {**p, "mass_rel": -1.0})


class _Inline(Executor):
    """Runs each submitted call at once, in this process (no mission: run_case is replaced)."""

    def submit(self, fn, *args, **kwargs):
        f = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except Exception as exc:
            f.set_exception(exc)
        return f


def test_resume_runs_exactly_the_cases_without_a_valid_result(tmp_path, monkeypatch):
    ran = []

    def fake_run_case(path, base, params):
        assert path == c.scenario_path and base == {"simulation": {"duration_s": 0.3}}
        ran.append(params["id"])
        if params.get("sample") == 2 and fake_run_case.fail:
            return {**params, "status": "failed", "error": "boom"}
        if params.get("sample") == 3 and fake_run_case.fail:
            raise RuntimeError("worker died")
        return {**params, "status": "ok", "error": "", "metric": float(params["sample"])}

    fake_run_case.fail = True
    monkeypatch.setattr(campaign, "run_case", fake_run_case)
    c = _campaign(tmp_path, CAMPAIGN.format(samples=5, a=0.2))
    ids = [p["id"] for p in cases(c)]
    out = tmp_path / "runs" / "out"  # a folder whose parent does not exist yet
    table = run_campaign(c, out, executor=_Inline())
    assert sorted(ran) == sorted(ids) and [r["id"] for r in table] == ids
    assert table[2]["status"] == "failed" and table[3]["status"] == "failed" and "RuntimeError: worker died" in table[3]["error"]
    assert (out / "cases.csv").is_file() and (out / "cases.parquet").is_file()
    assert (out / "campaign.toml").read_text() == c.source.read_text()
    # nothing to do: nothing runs
    ran.clear()
    run_campaign(c, out, executor=_Inline())
    assert ran == []
    # a lost and a torn result file (the torn one before good ones): exactly those two run again
    (out / "cases" / f"{ids[0]}.json").unlink()
    (out / "cases" / f"{ids[1]}.json").write_text('{"id": ')
    assert set(finished_rows(out)) == set(ids[2:])
    run_campaign(c, out, executor=_Inline())
    assert sorted(ran) == sorted([ids[0], ids[1]])
    # retry_failed: the failed cases run again, the good ones do not
    ran.clear()
    fake_run_case.fail = False
    table = run_campaign(c, out, executor=_Inline(), retry_failed=True)
    assert sorted(ran) == sorted([ids[2], ids[3]])
    assert all(r["status"] == "ok" for r in table) and [r["metric"] for r in table] == [0.0, 1.0, 2.0, 3.0, 4.0]
    rows = finished_rows(out)
    assert json.loads((out / "cases" / f"{ids[1]}.json").read_text()) == rows[ids[1]]
    assert finished_rows(tmp_path / "nowhere") == {}


def test_progress_and_the_campaign_s_own_executor(tmp_path, monkeypatch):
    """Without an executor the campaign makes its own (make_executor) and closes it; progress
    gets (done, of, row) once per case run."""
    monkeypatch.setattr(campaign, "run_case", lambda path, base, p: {**p, "status": "ok", "error": ""})
    made = []

    def fake_make_executor(dask, workers):
        made.append((dask, workers))
        return _Inline(), lambda: made.append("closed")

    monkeypatch.setattr(campaign, "make_executor", fake_make_executor)
    # case order (gain 1.0 first) is not the sorted order of the ids: the table keeps case order
    c = _campaign(tmp_path, CAMPAIGN.format(samples=3, a=0.2).replace("gain_scale = [1.0]", "gain_scale = [1.0, 0.5]"))
    seen = []
    table = run_campaign(c, tmp_path / "o", progress=lambda k, n, row: seen.append((k, n, row["id"])))
    assert made == [(None, None), "closed"]
    ids = [p["id"] for p in cases(c)]
    assert [s[:2] for s in seen] == [(k, 6) for k in range(1, 7)] and sorted(s[2] for s in seen) == sorted(ids)
    assert [r["id"] for r in table] == ids and ids != sorted(ids)
    # an executor given by the caller is the caller's to close
    made.clear()
    (tmp_path / "o" / "cases" / f"{ids[0]}.json").unlink()
    run_campaign(c, tmp_path / "o", executor=_Inline())
    assert made == []


@pytest.mark.parametrize("stop", ["interrupt", "terminate"])
def test_an_interrupted_campaign_keeps_its_rows_in_case_order_and_says_why_in_status(tmp_path, monkeypatch, stop):
    """Ctrl-C (KeyboardInterrupt) or SIGTERM (Terminated) after two cases: the campaign's own
    executor is closed once, with abort; the tables hold the finished rows in case order; STATUS
    says 'incomplete: interrupted' or 'incomplete: terminated'; a full run then says 'complete'."""
    from orbitgrasp.errors import Terminated
    from orbitgrasp.runio import status

    monkeypatch.setattr(campaign, "run_case", lambda path, base, p: {**p, "status": "ok", "error": ""})
    closes = []
    monkeypatch.setattr(campaign, "make_executor", lambda dask, workers: (_Inline(), lambda abort=False: closes.append(abort)))
    c = _campaign(tmp_path, CAMPAIGN.format(samples=3, a=0.2).replace("gain_scale = [1.0]", "gain_scale = [1.0, 0.5]"))
    ids = [p["id"] for p in cases(c)]
    out = tmp_path / "o"
    seen_status = []

    def progress(k, n, row):
        seen_status.append(status(out))
        if k == 2:
            raise KeyboardInterrupt() if stop == "interrupt" else Terminated(15)

    with pytest.raises(KeyboardInterrupt):
        run_campaign(c, out, progress=progress)
    assert seen_status == ["incomplete: running", "incomplete: running"]
    assert closes == [True]
    assert status(out) == ("incomplete: interrupted" if stop == "interrupt" else "incomplete: terminated")
    import csv

    with open(out / "cases.csv") as f:
        got = [r["id"] for r in csv.DictReader(f)]
    assert len(got) == 2 and got == [i for i in ids if i in got]
    closes.clear()
    table = run_campaign(c, out)
    assert status(out) == "complete" and closes == [False] and [r["id"] for r in table] == ids


def test_the_sensors_axis_and_its_id_label(tmp_path):
    """``[vary] sensors``: each case carries its ``sensors`` value; the id's label says
    ``-flight`` after the gain (before the sample) for the flight-like sensors only."""
    text = """
name = "sens"
scenario = "sim"
[vary]
gain_scale = [1.0]
sensors = ["scenario", "flight"]
"""
    cs = cases(_campaign(tmp_path, text))
    assert [c["sensors"] for c in cs] == ["scenario", "flight"]
    assert cs[0]["id"].startswith("unified-g1.00-") and "flight" not in cs[0]["id"]
    assert cs[1]["id"].startswith("unified-g1.00-flight-") and len(cs[1]["id"].split("-")) == 4
    # without the axis the cases carry no sensors key
    plain = cases(_campaign(tmp_path, text.replace('sensors = ["scenario", "flight"]\n', "")))
    assert "sensors" not in plain[0]
    p = {"variant": "unified", "gain_scale": 0.5, "sensors": "flight", "sample": 7}
    h = case_id(p, "b").split("-")[-1]
    assert case_id(p, "b") == f"unified-g0.50-flight-s007-{h}"
    assert case_id({**p, "sensors": "scenario"}, "b").startswith("unified-g0.50-s007-")


def test_an_interrupted_campaign_writes_its_rows_in_case_order_not_id_order(tmp_path, monkeypatch):
    """gain 1.0 before 0.5 in case order, after it in id order: the interrupted table keeps the
    case order."""
    monkeypatch.setattr(campaign, "run_case", lambda path, base, p: {**p, "status": "ok", "error": ""})
    monkeypatch.setattr(campaign, "make_executor", lambda dask, workers: (_Inline(), lambda abort=False: None))
    c = _campaign(tmp_path, CAMPAIGN.format(samples=1, a=0.2).replace("gain_scale = [1.0]", "gain_scale = [1.0, 0.5]"))
    ids = [p["id"] for p in cases(c)]
    assert ids != sorted(ids)
    out = tmp_path / "o"

    def progress(k, n, row):
        if k == n:
            raise KeyboardInterrupt()

    with pytest.raises(KeyboardInterrupt):
        run_campaign(c, out, progress=progress)
    import csv

    with open(out / "cases.csv") as f:
        assert [r["id"] for r in csv.DictReader(f)] == ids
