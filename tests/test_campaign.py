"""Campaigns: cases from a file, identical tables on a local pool and on a Dask cluster,
resume after an interruption, failures recorded."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import pytest

from orbitgrasp.studies.campaign import cases, finished_rows, load_campaign, make_executor, perturbed_client, run_campaign
from orbitgrasp.errors import ScenarioError

TINY = """
name = "tiny"
scenario = "sim"
duration_s = 0.3
[vary]
gain_scale = [0.5, 1.0]
[vary.client_uncertainty]
samples = 2
max_relative = 0.2
seed = 7
"""

METRICS = ["approach_max_ee_position_error_m", "approach_max_joint_tracking_error_deg", "final_linear_momentum_Ns", "status"]


@pytest.fixture
def tiny(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return load_campaign(p)


def test_cases_and_perturbation(tiny, sim):
    cs = cases(tiny)
    assert len(cs) == 4 and len({c["id"] for c in cs}) == 4
    assert cases(tiny) == cs  # reproducible (seeded)
    c = perturbed_client(sim.client, cs[0])
    assert c.body.mass == pytest.approx(sim.client.body.mass * (1 + cs[0]["mass_rel"]))
    assert abs(cs[0]["mass_rel"]) <= 0.2
    c.body.check("perturbed client")


def test_pool_and_dask_give_identical_tables(tiny, tmp_path):
    pytest.importorskip("dask.distributed")
    with ProcessPoolExecutor(2) as ex:
        a = run_campaign(tiny, tmp_path / "pool", executor=ex)
    ex, close = make_executor("local", 2)  # what `orbitgrasp campaign --dask local` runs on
    try:
        b = run_campaign(tiny, tmp_path / "dask", executor=ex)
    finally:
        close()
    assert [r["id"] for r in a] == [r["id"] for r in b]
    assert all(r["status"] == "ok" for r in a)
    for ra, rb in zip(a, b):
        for k in METRICS:
            assert ra[k] == rb[k], (k, ra[k], rb[k])
    assert (tmp_path / "pool" / "cases.csv").is_file() and (tmp_path / "dask" / "cases.parquet").is_file()


def test_killed_campaign_resumes_without_redoing_finished_cases(tmp_path):
    camp = tmp_path / "c.toml"
    # cases long enough (3 s of mission, about 0.5 s of wall time each) to be killed mid-campaign
    camp.write_text(TINY.replace("gain_scale = [0.5, 1.0]", "gain_scale = [0.5, 0.75, 1.0]")
                    .replace("duration_s = 0.3", "duration_s = 3.0"))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "orbitgrasp.cli", "campaign", str(camp), "--out", str(out), "--workers", "1", "--no-progress"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(finished_rows(out)) < 2:
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    before = finished_rows(out)
    assert 2 <= len(before) < 6
    mtimes = {i: (out / "cases" / f"{i}.json").stat().st_mtime_ns for i in before}
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    after = finished_rows(out)
    assert len(after) == 6
    for i, t in mtimes.items():  # finished cases were not run again
        assert (out / "cases" / f"{i}.json").stat().st_mtime_ns == t


def test_failed_case_is_recorded_and_campaign_goes_on(tmp_path, monkeypatch):
    camp = tmp_path / "c.toml"
    # gain scale 30: the end-effector damping becomes too stiff for 1 kHz (GainError) in that case
    camp.write_text(TINY.replace("gain_scale = [0.5, 1.0]", "gain_scale = [1.0, 30.0]").replace("samples = 2", "samples = 1"))
    with ProcessPoolExecutor(2) as ex:
        table = run_campaign(load_campaign(camp), tmp_path / "o", executor=ex)
    status = {r["gain_scale"]: r["status"] for r in table}
    assert status == {1.0: "ok", 30.0: "failed"}
    bad = next(r for r in table if r["status"] == "failed")
    assert "GainError" in bad["error"]


def test_bad_campaign_file(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text(TINY.replace("gain_scale", "gain_scal"))
    with pytest.raises(ScenarioError, match="unknown key"):
        load_campaign(p)
