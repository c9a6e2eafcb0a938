"""A new user's first hour (issue 15): the README's library snippet, signals, one-line errors,
the log's data dictionary, the generated references, honest figures and summaries."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from orbitgrasp import initial_measurement, load_scenario
from orbitgrasp.cli import main

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "orbitgrasp.cli"]  # (guarded __main__: Dask's spawned workers re-import it)


def _run_cli(args, timeout=240, **kw):
    return subprocess.run(CLI + list(args), capture_output=True, text=True, timeout=timeout, **kw)


def _one_line_error(res, *needles):
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith("campaign '")]
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr and "internal error" not in res.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


# --------------------------------------------------------------------------------------------
# 1. the library quick start


def _readme_python_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_python_blocks_run_as_written(tmp_path):
    """The README's python blocks, in order, in one interpreter (a later block may use what an
    earlier one defined, as a reader who pastes them one after the other)."""
    blocks = _readme_python_blocks()
    assert blocks, "the README has a python block"
    script = "\n".join(f"# --- README block {k + 1}\n{code}" for k, code in enumerate(blocks))
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "approach" in res.stdout and "no fault" in res.stdout, res.stdout


def test_initial_measurement_is_the_plants_first_measurement(sim):
    from orbitgrasp.mission import build_plant

    m, pm = initial_measurement(sim), build_plant(sim).measure()
    for f in dataclasses.fields(m):
        a, b = getattr(m, f.name), getattr(pm, f.name)
        np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), atol=1e-12, err_msg=f.name)


def test_initial_measurement_gives_a_command_without_fault(sim):
    from orbitgrasp import UnifiedController

    ctrl = UnifiedController.from_scenario(sim)
    cmd = ctrl.step(initial_measurement(sim))
    assert ctrl.info.fault == "" and ctrl.faults == 0
    assert np.abs(cmd.generalized()).max() > 0  # not the all-zero command of a rejected measurement


def test_step_info_is_documented_field_by_field():
    from orbitgrasp.control.unified import StepInfo

    doc = StepInfo.__doc__
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("`ctrl.info`"):]
    for f in dataclasses.fields(StepInfo):
        assert re.search(rf"^\s+{f.name}:", doc, flags=re.M), f"StepInfo docstring: {f.name}"
        assert f"`{f.name}`" in section, f"README ctrl.info table: {f.name}"
    assert "examples/pinocchio_plant.py" in readme


# --------------------------------------------------------------------------------------------
# 2. signals


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _wait_for(cond, timeout=120.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return True
        time.sleep(0.2)
    return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_signal_on_run_marks_the_folder_terminated(tmp_path, sig):
    out = tmp_path / "run"
    p = subprocess.Popen(CLI + ["run", "sim", "--out", str(out), "--no-replay", "--no-figures"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_for(lambda: (out / "STATUS").is_file() and (out / "scenario.json").is_file())
        time.sleep(1.0)  # in the mission
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 128 + sig, err
    assert (out / "STATUS").read_text().strip() == "incomplete: terminated"
    assert f"terminated ({sig.name})" in err and "Traceback" not in err


def test_sigterm_on_campaign_keeps_finished_cases_and_leaves_no_worker(tmp_path):
    camp = tmp_path / "c.toml"
    camp.write_text('name = "c"\nscenario = "sim"\nduration_s = 6.0\n[vary]\ngain_scale = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0]\n')
    out = tmp_path / "out"
    p = subprocess.Popen(CLI + ["campaign", str(camp), "--out", str(out), "--workers", "2"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_for(lambda: len(list((out / "cases").glob("*.json"))) >= 1 if (out / "cases").is_dir() else False, 240)
        kids = _children(p.pid)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
        time.sleep(5.0)
        left = [k for k in kids if _alive(k)]
    finally:
        p.kill()
    assert kids, "the pool had worker processes"
    assert not left, f"worker processes left after SIGTERM: {left}"
    assert p.returncode == 128 + signal.SIGTERM, err
    assert (out / "STATUS").read_text().strip() == "incomplete: terminated"
    finished = list((out / "cases").glob("*.json"))
    assert finished and (out / "cases.csv").is_file()
    assert len((out / "cases.csv").read_text().splitlines()) == len(finished) + 1


# --------------------------------------------------------------------------------------------
# 3. user mistakes: one line, exit 2


def test_out_is_a_file_or_unwritable(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    _one_line_error(_run_cli(["run", "sim", "--out", str(f)]), "--out", "not a folder")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):  # root ignores the mode bits: a path under a file instead
            bad = f / "sub"
        else:
            bad = ro / "sub"
        _one_line_error(_run_cli(["run", "sim", "--out", str(bad)]), "--out", "cannot write")
    finally:
        ro.chmod(0o700)


@pytest.fixture
def tiny_campaign(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text('name = "tiny"\nscenario = "sim"\nduration_s = 0.05\n[vary]\ngain_scale = [1.0]\n')
    return p


@pytest.mark.parametrize("flag", [["--workers", "-1"], ["--workers", "0"], ["--workers", "two"]])
def test_workers_below_one(tiny_campaign, flag):
    _one_line_error(_run_cli(["campaign", str(tiny_campaign), *flag]), "--workers")


def test_unreachable_dask_scheduler(tiny_campaign, tmp_path):
    from orbitgrasp.studies.campaign import DASK_CONNECT_TIMEOUT_S

    assert DASK_CONNECT_TIMEOUT_S <= 8
    line = _one_line_error(_run_cli(["campaign", str(tiny_campaign), "--out", str(tmp_path / "o"),
                                     "--dask", "tcp://127.0.0.1:1"], timeout=60), "--dask tcp://127.0.0.1:1")
    assert "no Dask scheduler answered" in line


def test_dask_not_installed(monkeypatch):
    from orbitgrasp.studies.campaign import make_executor
    from orbitgrasp.errors import OrbitgraspError

    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails as if not installed
    with pytest.raises(OrbitgraspError, match=r"--dask local: needs dask.distributed.*orbitgrasp\[campaign\]"):
        make_executor("local", 1)


def test_campaign_scenario_that_does_not_exist(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text('name = "bad"\nscenario = "nosuch"\n')
    assert main(["campaign", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(p) in err and "scenario" in err and "nosuch" in err


def test_duration_names_the_flag(capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "sim", "--duration", "-5"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--duration" in err and "sim.toml" not in err


def test_verbose_after_the_subcommand(tmp_path, capsys):
    assert main(["report", str(tmp_path), "-v"]) == 2  # accepted (was: unrecognized arguments)
    assert main(["-v", "report", str(tmp_path)]) == 2


def test_dask_local_is_quiet_and_has_no_dashboard(tiny_campaign, tmp_path):
    pytest.importorskip("dask.distributed")
    res = _run_cli(["campaign", str(tiny_campaign), "--out", str(tmp_path / "o"), "--dask", "local", "--workers", "1"])
    assert res.returncode == 0, res.stderr
    assert "INFO" not in res.stderr and "dashboard" not in res.stderr.lower(), res.stderr
    from orbitgrasp.studies.campaign import make_executor

    ex, close = make_executor("local", 2)
    try:
        client = ex._client
        info = client.scheduler_info()
        # no HTTP server anywhere: a Dask node registers its HTTP server (dashboard or not: the
        # health and metrics routes) as the service "dashboard"
        assert info["services"] == {}, info["services"]
        assert len(info["workers"]) == 2 and all(w["services"] == {} for w in info["workers"].values()), info["workers"]
        assert not client.run_on_scheduler(lambda dask_scheduler: hasattr(dask_scheduler, "http_server"))
        assert not any(client.run(lambda dask_worker: hasattr(dask_worker, "http_server")).values())
        assert client.cluster.dashboard_link == ""
        assert ex.submit(sum, [1, 2]).result() == 3  # and the cluster still computes
    finally:
        close()


def test_campaign_progress_without_a_terminal_has_no_carriage_returns(tiny_campaign, tmp_path):
    res = _run_cli(["campaign", str(tiny_campaign), "--out", str(tmp_path / "o"), "--workers", "1"])
    assert res.returncode == 0, res.stderr
    assert "\r" not in res.stderr
    assert re.search(r"^\[1/1\] .*: ok", res.stderr, flags=re.M), res.stderr


# --------------------------------------------------------------------------------------------
# 4., 5. the data dictionary and the generated references


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ux") / "run"
    res = _run_cli(["run", "sim", "--duration", "21", "--out", str(out), "--no-replay"], timeout=400)
    assert res.returncode == 0, res.stderr
    return out, res


def test_every_log_column_has_an_entry_in_the_dictionary(short_run):
    from orbitgrasp.analysis.logschema import BODY_ENTRIES, LOG_ENTRIES, OPTIONAL_LOG_ENTRIES, describe

    out, _ = short_run
    for fname, table in (("log.parquet", LOG_ENTRIES), ("bodies.parquet", BODY_ENTRIES)):
        schema = pq.read_schema(out / fname)
        missing = [f.name for f in schema if describe(f.name, table) is None]
        assert not missing, f"{fname}: columns without a data-dictionary entry: {missing}"
        for f in schema:
            md = f.metadata or {}
            assert {b"unit", b"frame", b"meaning"} <= set(md), f"{fname}: {f.name} has no field metadata"
    schema = pq.read_schema(out / "log.parquet")
    assert schema.field("F_c[3]").metadata[b"unit"] == b"N m"
    assert schema.field("F_c[0]").metadata[b"unit"] == b"N"
    assert b"E axes" in schema.field("F_c[0]").metadata[b"frame"]
    assert schema.field("base_twist[4]").metadata[b"unit"] == b"rad/s"
    names = {e.name for e in LOG_ENTRIES if not e.when} - OPTIONAL_LOG_ENTRIES  # (thrust: tests/test_thrusters_mission.py; the others: tests of their tables, e.g. test_estimation.py)
    written = {re.sub(r"\[\d+\]$", "", f.name) for f in schema}
    assert not names - written, f"dictionary entries no run writes: {names - written}"


def test_generated_docs_are_current():
    from orbitgrasp import docsgen

    assert docsgen.stale(ROOT) == [], "run: python tools/gen_docs.py"


def test_scenario_reference_lists_every_key_with_its_default_and_bounds():
    from orbitgrasp.scenario import ScenarioSpec, SimulationSpec

    text = (ROOT / "docs/scenario-reference.md").read_text()
    for name in ScenarioSpec.model_fields:
        assert f"| `{name}` |" in text
    for name in SimulationSpec.model_fields:
        assert f"| `{name}` |" in text
    assert re.search(r"\| `duration_s` \| number \| s \| \*\*required\*\* \| > 0, <= 1e\+06 \|", text)
    assert "ASSUMPTION" in text
    camp = (ROOT / "docs/campaign-reference.md").read_text()
    assert "| `max_relative` | number | - (fraction) | 0.2 | >= 0, < 0.9 |" in camp


# --------------------------------------------------------------------------------------------
# 6. figures and tables


def _rows(captured, settle):
    return [{"status": "ok", "variant": "unified", "gain_scale": g, "captured": captured,
             "approach_max_ee_position_error_m": 1e-7, "approach_max_ee_orientation_error_deg": 1e-5,
             "approach_max_joint_tracking_error_deg": 1e-4, "post_grasp_settling_time_s": s}
            for g, s in zip((0.3, 0.6, 1.0, 1.2), settle)]


def test_fig7b_marks_unsettled_cases_instead_of_dropping_them(tmp_path, monkeypatch):
    from orbitgrasp.viz import fig7

    seen = {}
    real_save = fig7._save

    def spy(fig, path):
        seen["axes"] = fig.axes
        return real_save(fig, path)

    monkeypatch.setattr(fig7, "_save", spy)
    fig7.fig_gain_sensitivity(_rows(True, [None, None, None, None]), tmp_path / "a.png")
    ax = seen["axes"][2]
    xs = np.concatenate([ln.get_xdata() for ln in ax.lines])
    assert sorted(set(np.round(xs, 6))) == [30, 60, 100, 120]  # every case is on the axis
    assert any("no case settled" in t.get_text() for t in ax.texts)
    fig7.fig_gain_sensitivity(_rows(True, [20.0, None, 10.0, 8.0]), tmp_path / "b.png")
    ax = seen["axes"][2]
    assert ax.get_xlim()[0] < 30 and ax.get_xlim()[1] > 120
    labels = [ln.get_label() for ln in ax.lines]
    assert "not settled by the end of the case" in labels


def test_variant_labels_name_the_gain_scale():
    from orbitgrasp.viz.fig7 import case_labels

    rows = [{"variant": v, "gain_scale": g} for v in ("unified", "no-force-qp") for g in (0.5, 1.0)]
    labels = case_labels(rows)
    assert len(set(labels)) == 4 and "unified, gains x0.5" in labels


def test_campaign_summary_says_what_a_dash_means():
    from orbitgrasp.studies.campaign import SUMMARY_LEGEND, summary

    rows = [{"variant": "unified", "gain_scale": 1.0, "status": "ok", "captured": True, "post_grasp_settling_time_s": None},
            {"variant": "unified", "gain_scale": 0.5, "status": "ok", "captured": False, "post_grasp_settling_time_s": None}]
    text = summary(rows)
    assert "unsettled" in text.splitlines()[1] and "unsettled" not in text.splitlines()[2]
    assert "unsettled" in SUMMARY_LEGEND and "'-'" in SUMMARY_LEGEND


def test_compare_title_table_and_peaks(short_run, tmp_path, monkeypatch, capsys):
    from orbitgrasp.viz import figures

    out, _ = short_run
    seen = {}
    real = figures._save

    def spy(fig, path):
        seen["title"] = fig._suptitle.get_text()
        seen["labels"] = [ln.get_label() for ln in fig.axes[0].lines]
        return real(fig, path)

    monkeypatch.setattr(figures, "_save", spy)
    assert main(["compare", str(out), str(out), "--out", str(tmp_path / "cmp.png")]) == 0
    text = capsys.readouterr().out
    assert "sim (unified)" not in seen["title"] and "2 runs" in seen["title"]
    m = json.loads((out / "metrics.json").read_text())
    assert any(f"peak {m['post_grasp_max_force_ratio']:.2f} at the control rate" in lb for lb in seen["labels"])
    table = text.split("figure:")[0].splitlines()
    assert max(len(ln) for ln in table) <= 110  # (was 230 characters, raw keys as headers)
    assert "post_grasp_max_force_ratio" not in table[0]
    assert "F/Fmax = post_grasp_max_force_ratio" in " ".join(table[4:])
    assert len({len(ln) for ln in table[:4]}) == 1  # header, units and rows aligned


# --------------------------------------------------------------------------------------------
# 7. the summary a GNC engineer expects; tune; progress


def test_summary_has_limits_momentum_split_and_a_verdict(short_run):
    out, res = short_run
    text = res.stdout
    assert "(limit 10 N)" in text and "(limit 7 Nm)" in text and "(limit 15 Nm)" in text
    assert "of which in the wheels" in text and "in the bodies (total - wheels)" in text
    assert re.search(r"verdict against the paper's claims: (PASS|FAIL)", text)
    assert re.search(r"^  PASS  max \|F_c\| / F_c,max \(force\) <= 1.03", text, flags=re.M)
    # the run ended 1 s after the grasp: the 45 s settling claim cannot be decided, not a pass
    assert re.search(r"^  n/a   post-grasp settling time <= Table III", text, flags=re.M)
    for msg in ("writing", "drawing the figures"):
        assert msg in res.stderr
    from orbitgrasp.viz.report import report_html

    page = report_html(out)
    assert "Verdict against the paper&#x27;s claims" in page or "Verdict against the paper's claims" in page
    assert 'id="verdict-table"' in page and "limit 15 Nm" in page


def test_replay_writing_reports_progress(tmp_path):
    from orbitgrasp.cli import write_visuals

    said = []
    with pytest.raises(Exception):  # an empty folder: what matters is that it said what it writes first
        write_visuals(tmp_path, say=said.append)
    assert said and "replay" in said[0]


def test_verdict_fails_what_breaks_a_claim_and_skips_what_does_not_apply():
    from orbitgrasp.analysis.verdict import overall, paper_verdict

    m = {"captured": True, "approach_max_ee_position_error_m": 1e-6, "approach_max_ee_orientation_error_deg": 1e-3,
         "approach_max_joint_tracking_error_deg": 1e-3, "post_grasp_settling_time_s": 30.0,
         "post_grasp_max_force_ratio": 1.2, "post_grasp_max_torque_ratio": 0.9,
         "approach_max_thruster_torque_Nm": 0.0, "post_grasp_max_thruster_torque_Nm": 15.0,
         "sim_time_s": 130.0, "capture_time_s": 20.0}
    checks = {c.claim: c for c in paper_verdict(m, "sim", tau_b_max=[15, 15, 15])}
    assert checks["max |F_c| / F_c,max (force) <= 1.03"].passed is False
    assert checks["max |F_c| / F_c,max (torque) <= 1.03"].passed is True
    assert overall(list(checks.values())).startswith("FAIL (1 of")
    off = {c.claim: c for c in paper_verdict(m, "sim", tau_b_max=[15, 15, 15], force_qp=False)}
    assert off["max |F_c| / F_c,max (force) <= 1.03"].passed is None
    m2 = dict(m, post_grasp_settling_time_s=None)
    assert {c.claim: c for c in paper_verdict(m2, "sim")}["post-grasp settling time <= Table III"].passed is False
    assert all(c.passed is None for c in paper_verdict(m, "my-scenario") if "Table III" in c.claim)


def test_verdict_judges_configuration_safety_and_stabilization():
    """A run whose bodies come closer than the margin, that hits the client, or whose stack never
    comes to rest cannot read PASS (Table I: T2's safe configuration, the post-grasp stabilization)."""
    from orbitgrasp.analysis.verdict import overall, paper_verdict

    ok = {"captured": True, "outcome": "captured", "collision": None, "min_clearance_m": 0.08,
          "min_clearance_pair": "link6 / handle", "clearance_margin_m": 0.05,
          "post_grasp_stack_settled": True, "post_grasp_stack_settling_time_s": 6.0}

    def claims(**change):
        return {c.claim: c for c in paper_verdict(dict(ok, **change), "my-scenario")}

    c = claims()
    assert c["no unplanned contact"].passed and c["bodies at least the clearance margin apart"].passed
    assert c["stack at rest by the end (stabilized)"].passed and overall(list(c.values())) == "PASS"
    near = claims(min_clearance_m=0.049)["bodies at least the clearance margin apart"]
    assert near.passed is False and near.limit == 0.05 and "link6 / handle" in near.why
    assert claims(min_clearance_m=0.05)["bodies at least the clearance margin apart"].passed is True
    hit = claims(outcome="collision", collision={"text": "collision of base and client"})
    assert hit["no unplanned contact"].passed is False and overall(list(hit.values())).startswith("FAIL")
    assert claims(post_grasp_stack_settled=False)["stack at rest by the end (stabilized)"].passed is False
    assert claims(captured=False)["stack at rest by the end (stabilized)"].passed is None
    assert claims(min_clearance_m=None)["bodies at least the clearance margin apart"].passed is None


def test_tune_proposes_gains_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "tune"
    assert main(["tune", "hil", "--out", str(out), "--zeta", "1.0"]) == 0
    text = capsys.readouterr().out
    assert "Proposed gains" in text and (out / "proposed.toml").is_file()
    sc = load_scenario(out / "proposed.toml")  # a valid scenario extending hil
    assert sc.name == "hil-tuned"
    assert not np.allclose(sc.gains_approach.K_De, load_scenario("hil").gains_approach.K_De)
    assert main(["tune", "hil", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["tune", "hil", "--out", str(out), "--force"]) == 0


def test_proposed_damping_reaches_the_asked_ratio(hil):
    from orbitgrasp.studies.tune import analyse, propose_gains, quadratic_modes, t1_stiffness

    rep = analyse(hil, samples=101)
    for p in propose_gains(rep, hil, {"approach": 1.0, "post-grasp": 0.7}):
        if p.limited_by_sampling:
            continue
        target = 1.0 if p.phase == "approach" else 0.7
        # every mode of both configurations at least the asked ratio
        for cfg in ("initial", "final"):
            ta = rep.get(p.phase, cfg, "T1")
            z = min(md.zeta for md in quadratic_modes(ta.Lambda, np.diag(p.K_De), t1_stiffness(p.K_Pe)))
            assert z >= 0.999 * target, (p.phase, cfg, z)
