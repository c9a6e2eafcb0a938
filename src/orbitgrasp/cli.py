"""orbitgrasp: fly, inspect, stress and tune the unified controller of an orbital manipulator.

Subcommands: run, report, replay, compare, campaign, tune (``orbitgrasp SUBCOMMAND --help``).

User errors (bad scenario, existing output folder, ...) print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import logging
import math
import shutil
import sys
from pathlib import Path

from .errors import OrbitgraspError

log = logging.getLogger("orbitgrasp")

SUMMARY_ROWS = [
    ("approach_max_ee_position_error_m", "max EE position error, approach", "m", 1.0),
    ("approach_max_ee_orientation_error_deg", "max EE orientation error, approach", "deg", 1.0),
    ("approach_max_joint_tracking_error_deg", "max joint tracking error, approach", "deg", 1.0),
    ("post_grasp_settling_time_s", "settling time after grasp (<0.1 deg/s)", "s", 1.0),
    ("approach_max_thruster_torque_Nm", "max thruster torque, approach", "Nm", 1.0),
    ("post_grasp_max_thruster_torque_Nm", "max thruster torque, post-grasp", "Nm", 1.0),
    ("post_grasp_max_force_ratio", "max |F_c,i|/F_c,max,i (force)", "-", 1.0),
    ("post_grasp_max_torque_ratio", "max |F_c,i|/F_c,max,i (torque)", "-", 1.0),
    ("capture_time_s", "capture time", "s", 1.0),
    ("final_linear_momentum_Ns", "final linear momentum", "Ns", 1.0),
    ("final_angular_momentum_Nms", "final angular momentum", "Nms", 1.0),
    ("final_wheel_momentum_Nms", "final wheel momentum", "Nms", 1.0),
    ("post_grasp_stack_settling_time_s", "stack at rest after grasp", "s", 1.0),
    ("post_grasp_peak_body_angular_momentum_Nms", "peak body momentum, post-grasp", "Nms", 1.0),
    ("final_body_angular_momentum_Nms", "final body momentum (total - wheels)", "Nms", 1.0),
    ("min_clearance_m", "min clearance", "m", 1.0),
    ("realtime_factor", "simulated s per wall s", "-", 1.0),
]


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


def summary_table(metrics: dict, scenario_name: str) -> str:
    from .analysis.metrics import PAPER_TABLE_III

    paper = PAPER_TABLE_III.get(scenario_name, {})
    lines = [f"outcome: {metrics.get('outcome', '?')}   captured: {_fmt(metrics.get('captured'))}"]
    w = max(len(r[1]) for r in SUMMARY_ROWS)
    lines.append(f"{'metric'.ljust(w)}  {'unit':>4}  {'this run':>10}  {'paper':>8}")
    for key, label, unit, _ in SUMMARY_ROWS:
        v = metrics.get(key)
        text = _fmt(v)
        if v is None and metrics.get("captured") and key in ("post_grasp_settling_time_s", "post_grasp_stack_settling_time_s"):
            text = "not settled within the run"
        lines.append(f"{label.ljust(w)}  {unit:>4}  {text:>10}  {_fmt(paper.get(key)):>8}")
    if metrics.get("min_clearance_m") is not None:
        ok = metrics["min_clearance_m"] >= metrics.get("clearance_margin_m", 0.05)
        lines.append(f"closest pair: {metrics.get('min_clearance_pair')} "
                     f"({'at least' if ok else 'BELOW'} the {_fmt(metrics.get('clearance_margin_m', 0.05))} m margin)")
    if metrics.get("collision"):
        c = metrics["collision"]
        lines.append(f"COLLISION: {' / '.join(c['bodies'])} at t = {_fmt(c['t_s'])} s, penetration "
                     f"{_fmt(c['penetration_m'])} m, contact impulse {_fmt(c['contact_impulse_Ns'])} N s")
    for h in metrics.get("joint_limit_hits") or []:
        lines.append(f"JOINT LIMIT: {h['joint']} at its {h['side']} limit from t = {_fmt(h['first_t_s'])} s")
    return "\n".join(lines)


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
    scenario = load_scenario(args.scenario, overrides)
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
            res = run_mission(scenario, controller=ctrl, progress=update, record_poses=True, loop=args.loop)
        finally:
            close()
        meta = run_meta(scenario, res.metrics, variant=args.variant or _variant(args))
        write_log(out / "log.parquet", res.log, meta)
        write_log(out / "bodies.parquet", res.poses, {"scenario": scenario.name, "what": "world poses of every body"})
        (out / "scene.xml").write_text(res.scene_xml)
        write_json(out / "snapshots.json", res.snapshots)
        write_json(out / "metrics.json", res.metrics)
        if not args.no_figures:
            from .analysis.figures import save_all

            save_all(res.log, meta, out)
        if not args.no_replay:
            write_visuals(out, report=False)
        c = res.metrics.get("collision")
        mark(out, "complete" if res.outcome != "collision" else
             f"complete: the mission ended in a collision of {' and '.join(c['bodies'])} at t = {c['t_s']:.3f} s")
        if not args.no_replay:  # last: the page describes the folder, STATUS included
            from .analysis.report import write_report

            write_report(out)
    except KeyboardInterrupt:
        mark(out, "incomplete: interrupted")
        raise
    except Exception as exc:
        mark(out, f"incomplete: {type(exc).__name__}: {exc}")
        raise
    print(summary_table(res.metrics, scenario.name))
    print(f"run folder: {out}")
    return 0


def write_visuals(out: Path, report: bool = True) -> list[Path]:
    """Replay (replay.html), the three stills and (with ``report``) the one-page report
    (report.html), which shows the folder's STATUS: write it once that is final."""
    from .analysis.replay import write_replay
    from .analysis.report import write_report
    from .analysis.snapshots import write_snapshots

    paths = [write_replay(out)]
    paths += write_snapshots(out)
    if report:
        paths.append(write_report(out))
    return paths


def cmd_replay(args) -> int:
    from .runio import status

    out = Path(args.dir)
    if not (out / "bodies.parquet").is_file() or not (out / "scene.xml").is_file():
        raise OrbitgraspError(f"{out}: no bodies.parquet / scene.xml (a run folder written by 'orbitgrasp run'); status: {status(out)}")
    for p in write_visuals(out):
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
        "capture_time_s": metrics.get("capture_time_s"),
        "n": scenario.servicer.n,
        "r": scenario.servicer.r,
    }


def cmd_report(args) -> int:
    from .analysis.figures import save_all
    from .analysis.logio import read_log
    from .runio import read_json, status

    out = Path(args.dir)
    if not (out / "log.parquet").is_file():
        raise OrbitgraspError(f"{out}: not a run folder (no log.parquet); status: {status(out)}")
    logd, meta = read_log(out / "log.parquet")
    metrics = read_json(out / "metrics.json")
    if not args.no_figures:
        save_all(logd, meta, out)
        from .analysis.report import write_report

        print(f"report: {write_report(out)}")
    print(summary_table(metrics, meta.get("scenario", "")))
    print(f"status: {status(out)}")
    return 0


def cmd_campaign(args) -> int:
    from .analysis.fig7 import campaign_figures
    from .campaign import cases, finished_rows, load_campaign, make_executor, run_campaign, summary

    camp = load_campaign(args.file)
    out = Path(args.out) if args.out else Path("runs") / f"campaign-{camp.name}"
    all_cases = cases(camp)
    done = finished_rows(out)
    print(f"campaign '{camp.name}': {len(all_cases)} cases, {sum(p['id'] in done for p in all_cases)} already finished in {out}",
          file=sys.stderr)
    executor, close = make_executor(args.dask, args.workers)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=len(all_cases) - sum(p["id"] in done for p in all_cases), unit="case", file=sys.stderr)

    def progress(k, total, row):
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{row['id']}: {row['status']}")

    try:
        table = run_campaign(camp, out, executor=executor, progress=progress, retry_failed=args.retry_failed)
    finally:
        if bar is not None:
            bar.close()
        close()
    figs = campaign_figures(table, out)
    print(summary(table))
    failed = [r for r in table if r.get("status") != "ok"]
    print(f"{len(table) - len(failed)} ok, {len(failed)} failed; table: {out / 'cases.csv'}, {out / 'cases.parquet'}")
    for f in figs:
        print(f"figure: {f}")
    return 0


def cmd_tune(args) -> int:
    from .analysis.tune import analyse, fig_tune, format_report
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario)
    report = analyse(scenario)
    text = format_report(report)
    print(text)
    out = Path(args.out) if args.out else Path("runs") / f"tune-{scenario.name}"
    out.mkdir(parents=True, exist_ok=True)
    (out / "tune.txt").write_text(text + "\n")
    fig = fig_tune(report, out / "tune.png")
    print(f"table: {out / 'tune.txt'}\nfigure: {fig}")
    return 0


def cmd_compare(args) -> int:
    from .analysis.figures import fig_comparison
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
    fig_comparison(logs, meta, out)
    keys = ["post_grasp_max_force_ratio", "post_grasp_max_torque_ratio", "approach_max_thruster_torque_Nm",
            "post_grasp_max_thruster_torque_Nm", "post_grasp_settling_time_s", "approach_max_ee_position_error_m"]
    w = max(len(r[0]) for r in rows)
    print("variant".ljust(w) + "".join(f"  {k:>34}" for k in keys))
    for name, m in rows:
        print(name.ljust(w) + "".join(f"  {_fmt(m.get(k)):>34}" for k in keys))
    print(f"figure: {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="orbitgrasp", description=__doc__.splitlines()[0])
    p.add_argument("-v", "--verbose", action="store_true", help="log more")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="fly a mission (approach, grasp, stabilization) and write its run folder")
    r.add_argument("scenario", help="'sim', 'hil' or a path to a scenario TOML file")
    r.add_argument("--out", help="run folder (default: runs/<name>-<time>)")
    r.add_argument("--force", action="store_true", help="overwrite an existing run folder")
    r.add_argument("--no-force-qp", action="store_true", help="switch off the interaction-force QP (eqs. 19-22)")
    r.add_argument("--no-torque-qp", action="store_true", help="switch off the torque-redistribution QP (eqs. 23-25)")
    r.add_argument("--duration", type=float, help="simulated time (s), overrides the scenario")
    r.add_argument("--no-figures", action="store_true", help="do not draw the figures")
    r.add_argument("--no-replay", action="store_true", help="no 3-D replay, stills or report.html")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--progress", action="store_true", help="progress bar even when stderr is not a terminal")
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
    ca.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    ca.add_argument("--retry-failed", action="store_true", help="run failed cases again")
    ca.add_argument("--no-progress", action="store_true")
    ca.set_defaults(func=cmd_campaign)

    rr = sub.add_parser("replay", help="(re)write the 3-D replay, the stills and report.html of a run folder")
    rr.add_argument("dir", help="a run folder written by 'orbitgrasp run'")
    rr.set_defaults(func=cmd_replay)

    tu = sub.add_parser("tune", help="gain design: linearized T1/T2 closed loop, modes, step and impulse responses")
    tu.add_argument("scenario", help="'sim', 'hil' or a scenario file")
    tu.add_argument("--out", help="folder for tune.txt and tune.png (default: runs/tune-<name>)")
    tu.set_defaults(func=cmd_tune)

    cp = sub.add_parser("compare", help="compare saved runs (e.g. with and without the QPs): table and figure")
    cp.add_argument("dirs", nargs="+", help="run folders")
    cp.add_argument("--out", default="comparison.png", help="figure file (PNG)")
    cp.set_defaults(func=cmd_compare)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except OrbitgraspError as exc:
        print(f"orbitgrasp: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("orbitgrasp: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug or a broken installation: one line, details with -v
        if args.verbose:
            raise
        print(f"orbitgrasp: internal error: {type(exc).__name__}: {exc} (run with -v for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
