"""orbitgrasp: fly, inspect, stress and tune the unified controller of an orbital manipulator.

Subcommands: run, report, replay, compare, campaign, tune (``orbitgrasp SUBCOMMAND --help``).

User errors (bad scenario, existing output folder, ...) print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import logging
import math
import shutil
import signal
import sys
from pathlib import Path

from .errors import OrbitgraspError, Terminated

log = logging.getLogger("orbitgrasp")

SUMMARY_ROWS = [
    ("approach_max_ee_position_error_m", "max EE position error, approach", "m"),
    ("approach_max_ee_orientation_error_deg", "max EE orientation error, approach", "deg"),
    ("approach_max_joint_tracking_error_deg", "max joint tracking error, approach", "deg"),
    ("post_grasp_settling_time_s", "settling time after grasp (joints < 0.1 deg/s)", "s"),
    ("post_grasp_stack_settling_time_s", "settling time of the stack after grasp", "s"),
    ("approach_max_thruster_torque_Nm", "max thruster torque, approach{tau}", "Nm"),
    ("post_grasp_max_thruster_torque_Nm", "max thruster torque, post-grasp{tau}", "Nm"),
    ("post_grasp_max_force_ratio", "max |F_c,i|/F_c,max,i, force{F}", "-"),
    ("post_grasp_max_torque_ratio", "max |F_c,i|/F_c,max,i, torque{T}", "-"),
    ("client_id_mass_error_rel", "identified client: mass error, relative", "-"),
    ("client_id_com_error_m", "identified client: CoM error", "m"),
    ("client_id_inertia_error_rel", "identified client: inertia error, rel. (Frobenius)", "-"),
    ("client_id_time_s", "identified client used from (after grasp)", "s"),
    ("capture_time_s", "capture time", "s"),
    # [sensors.flight] (sensing/feed.py): the client filter's error against the truth
    ("client_estimate_position_error_m", "client estimate error at capture, position", "m"),
    ("client_estimate_attitude_error_deg", "client estimate error at capture, attitude", "deg"),
    ("client_estimate_position_error_max_m", "  its max over the approach, position", "m"),
    ("client_estimate_attitude_error_max_deg", "  its max over the approach, attitude", "deg"),
    ("min_clearance_m", "min clearance between bodies", "m"),
    ("joint_limit_hits", "joint limit hits", "-"),
    ("final_linear_momentum_Ns", "final linear momentum", "Ns"),
    ("final_angular_momentum_Nms", "final angular momentum, total", "Nms"),
    ("final_wheel_momentum_Nms", "  of which in the wheels", "Nms"),
    ("final_body_angular_momentum_Nms", "  in the bodies (total - wheels)", "Nms"),
    ("post_grasp_peak_body_angular_momentum_Nms", "peak body angular momentum, post-grasp", "Nms"),
    # on/off thrusters (model = "pulsed"; actuation/pulsed.py)
    ("thruster_pulses", "thruster pulses, all thrusters", "-"),
    ("thruster_pulses_per_s", "pulses per s, busiest thruster", "1/s"),
    ("thruster_pulses_per_s_at_rest", "  the same, the stack at rest", "1/s"),
    ("thruster_hold_off_time_s", "thruster hold-off from (mission time)", "s"),
    ("propellant_kg", "propellant (hydrazine)", "kg"),
    ("total_impulse_Ns", "total thruster impulse", "Ns"),
    ("thruster_torque_period_max_Nm", "max thruster torque, valve-period mean", "Nm"),
    ("thrust_force_error_rms_N", "commanded - realized force, RMS over periods", "N"),
    ("thrust_torque_error_rms_Nm", "commanded - realized torque, RMS over periods", "Nm"),
    ("thruster_dump_impulse_Ns", "momentum dump: stack momentum it fired against", "Ns"),
    ("thruster_dump_residual_Ns", "  stack momentum left after it (estimate)", "Ns"),
    ("realtime_factor", "simulated s per wall s", "-"),
]
_OPTIONAL_ROWS = {"post_grasp_stack_settling_time_s", "min_clearance_m", "joint_limit_hits",
                  "post_grasp_peak_body_angular_momentum_Nms", "thruster_pulses", "thruster_pulses_per_s",
                  "thruster_pulses_per_s_at_rest", "thruster_hold_off_time_s", "propellant_kg", "total_impulse_Ns",
                  "thruster_torque_period_max_Nm", "thrust_force_error_rms_N", "thrust_torque_error_rms_Nm",
                  "thruster_dump_impulse_Ns", "thruster_dump_residual_Ns", "client_estimate_position_error_m",
                  "client_estimate_attitude_error_deg", "client_estimate_position_error_max_m",
                  "client_estimate_attitude_error_max_deg"}  # shown when the run has them


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.3g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"
    return str(v)


def body_angular_momentum(log: dict) -> float | None:
    """``|h_total - h_wheels|`` (N m s) at the end of a log: the angular momentum of the bodies
    (base, arm, client) without the wheels' spin; both in world axes about the system CoM."""
    try:
        return float(math.dist(log["momentum_angular"][-1], log["momentum_wheels"][-1]))
    except (KeyError, IndexError, TypeError):
        return None


def qp_switches(meta: dict) -> tuple[bool, bool]:
    """(force QP on, torque QP on) of a run, from its log metadata (older logs: the variant)."""
    variant = str(meta.get("variant", ""))
    return (bool(meta.get("force_qp", "no-force-qp" not in variant)),
            bool(meta.get("torque_qp", "no-torque-qp" not in variant)))


def summary_table(metrics: dict, scenario_name: str, meta: dict | None = None, log: dict | None = None) -> str:
    """The run's metrics beside the paper's Table III, the limits beside the ratios, and the
    verdict against the paper's claims (:mod:`orbitgrasp.analysis.verdict`). ``meta``: the log's
    metadata (limits, QP switches); ``log``: to split the final angular momentum if the metrics
    do not."""
    from .analysis.metrics import PAPER_TABLE_III
    from .analysis.verdict import overall, paper_verdict, verdict_lines

    meta = meta or {}
    m = dict(metrics)
    if m.get("final_body_angular_momentum_Nms") is None and log is not None:
        m["final_body_angular_momentum_Nms"] = body_angular_momentum(log)
    F, tau = meta.get("F_c_max"), meta.get("tau_b_max_Nm")
    fill = {"F": f" (limit {_fmt(float(max(F[:3])))} N)" if F else "",
            "T": f" (limit {_fmt(float(max(F[3:])))} Nm)" if F else "",
            "tau": f" (limit {_fmt(float(max(tau)))} Nm)" if tau else ""}
    # a scenario with flight-like sensing beside the column of the paper's scenario it extends
    # (sim_flight: SIM, ideal sensing in the paper; hil_hardware: HIL, the facility's sensing)
    column = meta.get("paper_column") or scenario_name
    paper = PAPER_TABLE_III.get(column, {})
    identified = m.get("client_id_samples") is not None  # [client.identification]: its rows, "never" included
    rows = [(k, label.format(**fill), unit) for k, label, unit in SUMMARY_ROWS
            if (k not in _OPTIONAL_ROWS or m.get(k) is not None) and (identified or not k.startswith("client_id_"))]
    lines = [f"outcome: {m.get('outcome', '?')}   captured: {_fmt(m.get('captured'))}", _paths_line(m)]
    w = max(len(r[1]) for r in rows)
    head = "paper" if column == scenario_name or not paper else f"paper {column.upper()}"
    lines.append(f"{'metric'.ljust(w)}  {'unit':>4}  {'this run':>10}  {head:>8}")
    for key, label, unit in rows:
        v = m.get(key)
        if key in ("post_grasp_settling_time_s", "post_grasp_stack_settling_time_s") and m.get("captured") and (v is None or (isinstance(v, float) and not math.isfinite(v))):
            cell = "not settled within the run"
        elif key == "client_id_time_s" and v is None:
            cell = "never (not confident)"
        else:
            cell = _fmt(v)
        lines.append(f"{label.ljust(w)}  {unit:>4}  {cell:>10}  {_fmt(paper.get(key)):>8}")
    if m.get("min_clearance_m") is not None:
        ok = m["min_clearance_m"] >= m.get("clearance_margin_m", 0.05)
        lines.append(f"closest pair: {m.get('min_clearance_pair')} "
                     f"({'at least' if ok else 'BELOW'} the {_fmt(m.get('clearance_margin_m', 0.05))} m margin)")
    if m.get("collision"):
        c = m["collision"]
        lines.append(f"COLLISION: {' / '.join(c['bodies'])} at t = {_fmt(c['t_s'])} s, penetration "
                     f"{_fmt(c['penetration_m'])} m, contact impulse {_fmt(c['contact_impulse_Ns'])} N s")
    for h in m.get("joint_limit_hits") or []:
        lines.append(f"JOINT LIMIT: {h['joint']} at its {h['side']} limit from t = {_fmt(h['first_t_s'])} s")
    force_qp, torque_qp = qp_switches(meta)
    # the verdict against the column only where the paper flew real sensors (HIL, on hardware):
    # its SIM column assumes ideal sensing, so a flight-sensing SIM run has no Table III claims
    judged = column if column == "hil" else scenario_name
    checks = paper_verdict(m, judged, tau_b_max=tau, force_qp=force_qp, torque_qp=torque_qp)
    lines.append(f"verdict against the paper's claims: {overall(checks)}")
    lines += ["  " + ln for ln in verdict_lines(checks)]
    return "\n".join(lines)


def _say(msg: str) -> None:
    """A progress line on stderr (stdout keeps the results)."""
    print(msg, file=sys.stderr, flush=True)


def _paths_line(metrics: dict) -> str:
    """Which controller core and mission loop ran (metrics controller_core, mission_loop)."""
    core = metrics.get("controller_core", "?")
    note = " (numpy path, slower)" if core == "reference" else ""
    c, p = metrics.get("compiled_loop_steps"), metrics.get("python_loop_steps")
    steps = f" ({c} of {c + p} steps compiled)" if isinstance(c, int) and isinstance(p, int) else ""
    return f"core: {core}{note}   loop: {metrics.get('mission_loop', '?')}{steps}"


def _progress_bar(enabled: bool, total: float):
    if not enabled:
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=round(total), unit="sim s", file=sys.stderr, dynamic_ncols=True, leave=True)

    def update(t, _t_end):
        bar.n = min(round(t), bar.total)
        bar.refresh()

    return update, bar.close


def cmd_run(args) -> int:
    from .analysis.logio import write_log
    from .control.unified import UnifiedController
    from .mission import run_mission
    from .runio import mark, new_run_dir, prepare_out_dir, write_json
    from .scenario import load_scenario

    overrides = {}
    if args.no_force_qp:
        overrides.setdefault("qp", {})["force"] = False
    if args.no_torque_qp:
        overrides.setdefault("qp", {})["torque"] = False
    if args.duration is not None:
        overrides.setdefault("simulation", {})["duration_s"] = args.duration
    if args.engine is not None:
        overrides.setdefault("simulation", {})["engine"] = args.engine
    scenario = load_scenario(args.scenario, overrides)
    if args.vizard and scenario.spec.simulation.engine != "basilisk":
        raise OrbitgraspError("--vizard needs the Basilisk engine (--engine basilisk, or [simulation] engine = \"basilisk\")")
    if scenario.spec.simulation.engine == "basilisk":  # without the extra: the one-line error before any folder
        from .plants.basilisk import require_basilisk

        require_basilisk()
    out = Path(args.out) if args.out else new_run_dir(Path("runs"), scenario.name)
    out = prepare_out_dir(out, args.force)
    try:
        src = Path(scenario.source)
        if src.is_file():
            shutil.copyfile(src, out / "scenario.toml")
        write_json(out / "scenario.json", {"source": scenario.source, "overrides": overrides,
                                            "spec": scenario.spec.model_dump(mode="json")})
        ctrl = UnifiedController.from_scenario(scenario)
        update, close = _progress_bar(not args.no_progress and sys.stderr.isatty() or args.progress,
                                      scenario.spec.simulation.duration_s)
        try:
            res = run_mission(scenario, controller=ctrl, progress=update, record_poses=True, loop=args.loop,
                              vizard=out / "vizard.bin" if args.vizard else None)
        finally:
            close()
        meta = run_meta(scenario, res.metrics, variant=args.variant or _variant(args))
        _say(f"writing {out / 'log.parquet'} and the metrics")
        write_log(out / "log.parquet", res.log, meta)
        from .analysis.logschema import BODY_ENTRIES

        write_log(out / "bodies.parquet", res.poses, {"scenario": scenario.name, "what": "world poses of every body"},
                  dictionary=BODY_ENTRIES)
        (out / "scene.xml").write_text(res.scene_xml)
        write_json(out / "snapshots.json", res.snapshots)
        write_json(out / "metrics.json", res.metrics)
        if not args.no_figures:
            from .viz.figures import save_all

            _say("drawing the figures (fig5_tasks.png, fig6_momentum.png)")
            save_all(res.log, meta, out)
        if not args.no_replay:
            write_visuals(out, report=False, say=_say)
        c = res.metrics.get("collision")
        mark(out, "complete" if res.outcome != "collision" else
             f"complete: the mission ended in a collision of {' and '.join(c['bodies'])} at t = {c['t_s']:.3f} s")
        if not args.no_replay:  # last: the page describes the folder, STATUS included
            from .viz.report import write_report

            _say("writing report.html")
            write_report(out)
    except KeyboardInterrupt as exc:
        mark(out, "incomplete: terminated" if isinstance(exc, Terminated) else "incomplete: interrupted")
        raise
    except Exception as exc:
        mark(out, f"incomplete: {type(exc).__name__}: {exc}")
        raise
    print(summary_table(res.metrics, scenario.name, meta, res.log))
    print(f"run folder: {out}")
    return 0


def write_visuals(out: Path, report: bool = True, say=None) -> list[Path]:
    """Replay (replay.html), the three stills and (with ``report``) the one-page report
    (report.html), which shows the folder's STATUS: write it once that is final. ``say(msg)``
    is told what is being written (progress)."""
    from .viz.replay import write_replay
    from .viz.report import write_report
    from .viz.snapshots import write_snapshots

    say = say or (lambda msg: None)
    say("writing the 3-D replay (replay.html)")
    paths = [write_replay(out)]
    say("drawing the stills (snapshot_start.png, snapshot_grasp.png, snapshot_end.png)")
    paths += write_snapshots(out)
    if report:
        say("writing report.html")
        paths.append(write_report(out))
    return paths


def cmd_replay(args) -> int:
    from .runio import status

    out = Path(args.dir)
    if not (out / "bodies.parquet").is_file() or not (out / "scene.xml").is_file():
        raise OrbitgraspError(f"{out}: no bodies.parquet / scene.xml (a run folder written by 'orbitgrasp run'); status: {status(out)}")
    for p in write_visuals(out, say=_say):
        print(f"{p}  ({p.stat().st_size / 1e6:.2f} MB)")
    return 0


def _variant(args) -> str:
    parts = []
    if args.no_force_qp:
        parts.append("no-force-qp")
    if args.no_torque_qp:
        parts.append("no-torque-qp")
    return ",".join(parts) or "unified"


def run_meta(scenario, metrics: dict, variant: str = "unified") -> dict:
    s = scenario.spec
    return {
        "scenario": scenario.name,
        "variant": variant,
        "F_c_max": list(s.qp.F_c_max),
        "tau_b_max_Nm": list(s.qp.tau_b_max_Nm),
        "force_qp": bool(s.qp.force),
        "torque_qp": bool(s.qp.torque),
        "capture_time_s": metrics.get("capture_time_s"),
        "n": scenario.servicer.n,
        "r": scenario.servicer.r,
        "thrusters": s.servicer.thrusters.model,  # "ideal" or "pulsed" (on/off thrusters)
        "valve_period_s": None if scenario.thruster_layout is None else scenario.thruster_layout.valve_period,
        # the summary's paper column: with [sensors.flight], that of the paper's scenario it extends
        "paper_column": s.extends if s.sensors.flight is not None and s.extends in ("sim", "hil") else scenario.name,
    }


def cmd_report(args) -> int:
    from .viz.figures import save_all
    from .analysis.logio import read_log
    from .runio import read_json, status

    out = Path(args.dir)
    if not (out / "log.parquet").is_file():
        raise OrbitgraspError(f"{out}: not a run folder (no log.parquet); status: {status(out)}")
    logd, meta = read_log(out / "log.parquet")
    metrics = read_json(out / "metrics.json")
    if not args.no_figures:
        save_all(logd, meta, out)
        from .viz.report import write_report

        print(f"report: {write_report(out)}")
    print(summary_table(metrics, meta.get("scenario", ""), meta, logd))
    print(f"status: {status(out)}")
    return 0


def cmd_campaign(args) -> int:
    from .viz.fig7 import campaign_figures
    from .studies.campaign import SUMMARY_LEGEND, cases, finished_rows, load_campaign, make_executor, run_campaign, summary
    from .runio import ensure_folder

    camp = load_campaign(args.file)
    out = ensure_folder(Path(args.out) if args.out else Path("runs") / f"campaign-{camp.name}")
    all_cases = cases(camp)
    done = finished_rows(out)
    n_done = sum(p["id"] in done for p in all_cases)
    _say(f"campaign '{camp.name}': {len(all_cases)} cases, {n_done} already finished in {out}")
    executor, close = make_executor(args.dask, args.workers, verbose=args.verbose)
    bar = None
    tty = sys.stderr.isatty()
    if not args.no_progress and (tty or args.progress):
        from tqdm import tqdm

        bar = tqdm(total=len(all_cases) - n_done, unit="case", file=sys.stderr)

    def progress(k, total, row):
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{row['id']}: {row['status']}")
        elif not args.no_progress:  # not a terminal: one plain line per case, no \r frames
            _say(f"[{k}/{total}] {row['id']}: {row['status']} ({row.get('case_wall_time_s', float('nan')):.1f} s)")

    try:
        table = run_campaign(camp, out, executor=executor, progress=progress, retry_failed=args.retry_failed)
    except BaseException:  # Ctrl-C, SIGTERM, SIGHUP or a failure: stop the workers now, leave none behind
        close(abort=True)
        raise
    else:
        close()
    finally:
        if bar is not None:
            bar.close()
    _say("drawing the campaign figures")
    figs = campaign_figures(table, out)
    print(summary(table))
    print(SUMMARY_LEGEND)
    failed = [r for r in table if r.get("status") != "ok"]
    print(f"{len(table) - len(failed)} ok, {len(failed)} failed; table: {out / 'cases.csv'}, {out / 'cases.parquet'}")
    for f in figs:
        print(f"figure: {f}")
    return 0


def cmd_tune(args) -> int:
    from .studies.tune import analyse, fig_tune, format_report, proposal_toml, propose_gains
    from .runio import prepare_out_dir, write_text
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario)
    out = prepare_out_dir(Path(args.out) if args.out else Path("runs") / f"tune-{scenario.name}", args.force)
    report = analyse(scenario)
    text = format_report(report)
    proposals = propose_gains(report, scenario, {"approach": args.zeta, "post-grasp": args.zeta_post},
                              {"approach": args.bandwidth_hz, "post-grasp": args.bandwidth_hz_post})
    toml_text = proposal_toml(proposals, scenario)
    print(text)
    print("Proposed gains (fly them with: orbitgrasp run " + str(out / "proposed.toml") + "):")
    print(toml_text)
    write_text(out / "tune.txt", text + "\n")
    write_text(out / "proposed.toml", toml_text)
    _say("drawing tune.png")
    fig = fig_tune(report, out / "tune.png")
    from .runio import mark

    mark(out, "complete")
    print(f"table: {out / 'tune.txt'}\nproposed gains: {out / 'proposed.toml'}\nfigure: {fig}")
    return 0


COMPARE_COLUMNS = [  # (metrics key, header, unit)
    ("post_grasp_max_force_ratio", "F/Fmax", "-"),
    ("post_grasp_max_torque_ratio", "T/Tmax", "-"),
    ("approach_max_thruster_torque_Nm", "thr. appr.", "Nm"),
    ("post_grasp_max_thruster_torque_Nm", "thr. post", "Nm"),
    ("post_grasp_settling_time_s", "settling", "s"),
    ("approach_max_ee_position_error_m", "EE err. appr.", "m"),
]


def compare_table(rows: list[tuple[str, dict]]) -> str:
    """The comparison table: one row per run, short headers with units, a legend of the keys.
    Values are the exact control-rate peaks of metrics.json (the figure marks the same)."""
    w = max(len("run"), *(len(r[0]) for r in rows))
    cw = [max(len(h), len(f"[{u}]"), 11 if k == "post_grasp_settling_time_s" else 9) for k, h, u in COMPARE_COLUMNS]
    lines = ["run".ljust(w) + "".join(f"  {h:>{c}}" for (_, h, _), c in zip(COMPARE_COLUMNS, cw)),
             " " * w + "".join(f"  {'[' + u + ']':>{c}}" for (_, _, u), c in zip(COMPARE_COLUMNS, cw))]
    for name, m in rows:
        cells = []
        for (k, _, _), c in zip(COMPARE_COLUMNS, cw):
            v = m.get(k)
            cell = "not settled" if k == "post_grasp_settling_time_s" and m.get("captured") and v is None else _fmt(v)
            cells.append(f"  {cell:>{c}}")
        lines.append(name.ljust(w) + "".join(cells))
    import textwrap

    legend = "columns: " + "; ".join(f"{h} = {k}" for k, h, _ in COMPARE_COLUMNS) + \
        " (metrics.json, control-rate peaks; '-': not measured)"
    lines += textwrap.wrap(legend, 100, break_on_hyphens=False)
    return "\n".join(lines)


def cmd_compare(args) -> int:
    from .viz.figures import fig_comparison
    from .analysis.logio import read_log
    from .runio import read_json

    logs, meta, rows = {}, None, []
    for d in args.dirs:
        d = Path(d)
        if not (d / "log.parquet").is_file():
            raise OrbitgraspError(f"{d}: not a run folder (no log.parquet)")
        log_d, meta_d = read_log(d / "log.parquet")
        name = meta_d.get("variant") or d.name
        if name in logs:
            name = d.name
        logs[name] = log_d
        meta = meta or meta_d
        rows.append((name, read_json(d / "metrics.json")))
    out = Path(args.out)
    if out.is_dir():
        raise OrbitgraspError(f"--out {out}: is a folder (name a PNG file)")
    try:
        fig_comparison(logs, meta, out, metrics=dict(rows))
    except OSError as exc:
        raise OrbitgraspError(f"--out {out}: cannot write the figure ({exc.strerror or exc})") from None
    print(compare_table(rows))
    print(f"figure: {out}")
    return 0


def _positive(what: str):
    """An argparse type: a finite number > 0, else one line naming ``what`` was expected."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} > 0, got {text!r}") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"expected {what} > 0, got {text!r}")
        return v

    return parse


_positive_float = _positive("a number of seconds")
_ratio = _positive("a damping ratio")


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return v




class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2): ``orbitgrasp run: error: argument --duration: ...``."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="orbitgrasp", description=__doc__.splitlines()[0])
    p.add_argument("-v", "--verbose", action="store_true", help="log more, and tracebacks of internal errors")
    common = argparse.ArgumentParser(add_help=False)  # -v also after the subcommand
    common.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add = sub.add_parser

    def add_parser(name, **kw):
        return _add(name, parents=[common], **kw)

    sub.add_parser = add_parser

    r = sub.add_parser("run", help="fly a mission (approach, grasp, stabilization) and write its run folder")
    r.add_argument("scenario", help="'sim', 'hil' or a path to a scenario TOML file")
    r.add_argument("--out", help="run folder (default: runs/<name>-<time>)")
    r.add_argument("--force", action="store_true", help="overwrite an existing run folder")
    r.add_argument("--no-force-qp", action="store_true", help="switch off the interaction-force QP (eqs. 19-22)")
    r.add_argument("--no-torque-qp", action="store_true", help="switch off the torque-redistribution QP (eqs. 23-25)")
    r.add_argument("--duration", type=_positive_float, help="simulated time (s), overrides the scenario")
    r.add_argument("--no-figures", action="store_true", help="do not draw the figures")
    r.add_argument("--no-replay", action="store_true", help="no 3-D replay, stills or report.html")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--progress", action="store_true", help="progress bar even when stderr is not a terminal")
    r.add_argument("--engine", choices=("mujoco", "basilisk"),
                   help="simulation engine (default: the scenario's [simulation] engine, mujoco); basilisk needs "
                        'the optional extra: pip install -e ".[basilisk]"')
    r.add_argument("--vizard", action="store_true",
                   help="also write vizard.bin, a recording of the run for Basilisk's Vizard viewer (Basilisk engine)")
    r.add_argument("--loop", choices=("auto", "compiled", "python"), default="auto",
                   help="mission loop: the compiled one for its plain steps when it applies (auto, the default), "
                        "compiled (fail if it does not apply) or python")
    r.add_argument("--variant", help=argparse.SUPPRESS)
    r.set_defaults(func=cmd_run)

    rp = sub.add_parser("report", help="re-print the summary and re-draw the figures of a saved run")
    rp.add_argument("dir", help="a run folder written by 'orbitgrasp run'")
    rp.add_argument("--no-figures", action="store_true")
    rp.set_defaults(func=cmd_report)

    ca = sub.add_parser("campaign", help="run a campaign file (gains, client uncertainty, variants) on a pool or Dask")
    ca.add_argument("file", help="campaign TOML file (see campaigns/)")
    ca.add_argument("--out", help="campaign folder (default: runs/campaign-<name>); re-running resumes")
    ca.add_argument("--dask", help="Dask scheduler address, or 'local' to start a local cluster")
    ca.add_argument("--workers", type=_positive_int, help="worker processes, >= 1 (default: all cores)")
    ca.add_argument("--retry-failed", action="store_true", help="run failed cases again")
    ca.add_argument("--no-progress", action="store_true", help="no progress bar or progress lines")
    ca.add_argument("--progress", action="store_true", help="a progress bar even when stderr is not a terminal "
                                                            "(otherwise: one line per finished case)")
    ca.set_defaults(func=cmd_campaign)

    rr = sub.add_parser("replay", help="(re)write the 3-D replay, the stills and report.html of a run folder")
    rr.add_argument("dir", help="a run folder written by 'orbitgrasp run'")
    rr.set_defaults(func=cmd_replay)

    tu = sub.add_parser("tune", help="gain design: linearized T1/T2 closed loop, modes, step and impulse responses")
    tu.add_argument("scenario", help="'sim', 'hil' or a scenario file")
    tu.add_argument("--out", help="folder for tune.txt, proposed.toml and tune.png (default: runs/tune-<name>)")
    tu.add_argument("--force", action="store_true", help="overwrite an existing folder")
    tu.add_argument("--zeta", type=_ratio, default=1.0,
                    help="damping ratio the proposed approach gains aim at (default 1: no overshoot)")
    tu.add_argument("--zeta-post", type=_ratio, default=1.0, help="the same for the post-grasp gains (default 1)")
    tu.add_argument("--bandwidth-hz", type=_positive("a frequency in Hz"), help="also propose the approach stiffnesses for this natural frequency")
    tu.add_argument("--bandwidth-hz-post", type=_ratio, help="the same for the post-grasp stiffnesses")
    tu.set_defaults(func=cmd_tune)

    cp = sub.add_parser("compare", help="compare saved runs (e.g. with and without the QPs): table and figure")
    cp.add_argument("dirs", nargs="+", help="run folders")
    cp.add_argument("--out", default="comparison.png", help="figure file (PNG)")
    cp.set_defaults(func=cmd_compare)
    return p


def _raise_terminated(signum, _frame):
    raise Terminated(signum)


def _install_signal_handlers() -> dict:
    """SIGTERM and SIGHUP end a command like Ctrl-C does (folders marked, pools stopped)."""
    old = {}
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None:
            old[sig] = signal.signal(sig, _raise_terminated)
    return old


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        old = _install_signal_handlers()
    except ValueError:  # not the main thread (main() called from a thread): no handlers
        old = {}
    try:
        return args.func(args)
    except OrbitgraspError as exc:
        print(f"orbitgrasp: error: {exc}", file=sys.stderr)
        return 2
    except Terminated as exc:
        print(f"orbitgrasp: terminated ({exc.signame})", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("orbitgrasp: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug or a broken installation: one line, details with -v
        if args.verbose:
            raise
        print(f"orbitgrasp: internal error: {type(exc).__name__}: {exc} (run with -v for the traceback)", file=sys.stderr)
        return 1
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
