"""A one-page, self-contained HTML report of a run folder: ``report.html``.

:func:`write_report` reads what the run folder has and writes one HTML page with no external
references (images are inlined as base64 ``data:`` URIs, styles are inline, the page itself
needs no script):

1. the scenario: name, description, masses, and the key assumptions of the resolved scenario
   (``scenario.json`` ``spec``: initial state, approach, capture tolerances, limits, QPs,
   simulation settings; ``scenario.toml`` as a fallback for name and description);
2. the outcome (``metrics.json`` and ``STATUS``);
3. the metrics table next to the paper's Table III
   (:data:`orbitgrasp.analysis.metrics.PAPER_TABLE_III` for the scenario's name);
4. the stills ``snapshot_start.png``, ``snapshot_grasp.png``, ``snapshot_end.png``;
5. the 3-D replay: ``replay.html`` embedded in an ``<iframe srcdoc>`` (it is self-contained,
   about 1.5 MB for the 130 s SIM run) when it is smaller than :data:`EMBED_REPLAY_MAX_BYTES`,
   always with a link to open it on its own;
6. the figures ``fig5_tasks.png`` and ``fig6_momentum.png``;
7. every file of the run folder, linked (relative links) with its size.

Missing or unreadable files do not stop the report: the page says what is missing where it
would have been shown, and lists it at the top. The report does not create missing files
(see :func:`orbitgrasp.viz.replay.write_replay` and
:func:`orbitgrasp.viz.snapshots.write_snapshots`).
"""

from __future__ import annotations

import base64
import html
import json
import math
import time
from pathlib import Path

from ..runio import write_text
from ..analysis.metrics import PAPER_TABLE_III

EMBED_REPLAY_MAX_BYTES = 25_000_000

FIGURES = (("fig5_tasks.png", "Tasks T1 to T3, approach and post-grasp (paper Fig. 5)"),
           ("fig6_momentum.png", "Momentum of servicer and client (paper Fig. 6)"))
SNAPSHOTS = (("snapshot_start.png", "start"), ("snapshot_grasp.png", "grasp"), ("snapshot_end.png", "end"))
EXPECTED = ("STATUS", "scenario.toml", "scenario.json", "metrics.json", "log.parquet", "bodies.parquet", "scene.xml",
            "snapshots.json", "fig5_tasks.png", "fig6_momentum.png", "snapshot_start.png", "snapshot_grasp.png",
            "snapshot_end.png", "replay.html")

# (metrics key, label, unit); keys of metrics.json not listed here are appended with their name
METRIC_ROWS = [
    ("approach_max_ee_position_error_m", "max end-effector position error, approach", "m"),
    ("approach_max_ee_orientation_error_deg", "max end-effector orientation error, approach", "deg"),
    ("approach_max_joint_tracking_error_deg", "max joint tracking error, approach", "deg"),
    ("post_grasp_settling_time_s", "settling time after grasp (every joint < 0.1 deg/s)", "s"),
    ("approach_max_thruster_torque_Nm", "max thruster torque, approach", "N m"),
    ("post_grasp_max_thruster_torque_Nm", "max thruster torque, post-grasp", "N m"),
    ("post_grasp_max_force_ratio", "max |F_c,i| / F_c,max,i, force", "-"),
    ("post_grasp_max_torque_ratio", "max |F_c,i| / F_c,max,i, torque", "-"),
    ("client_id_mass_error_rel", "identified client: mass error, relative (of the estimate used, else the last)", "-"),
    ("client_id_com_error_m", "identified client: CoM error", "m"),
    ("client_id_inertia_error_rel", "identified client: inertia error about the CoM, relative Frobenius norm", "-"),
    ("client_id_time_s", "identified client used from, after the grasp (- : never confident)", "s"),
    ("post_grasp_peak_linear_momentum_Ns", "peak linear momentum, post-grasp", "N s"),
    ("capture_time_s", "capture time", "s"),
    ("capture_position_error_m", "end-effector to grasp distance at capture", "m"),
    ("capture_relative_speed_m_s", "relative speed at capture", "m/s"),
    ("final_linear_momentum_Ns", "final linear momentum", "N s"),
    ("final_angular_momentum_Nms", "final angular momentum", "N m s"),
    ("final_wheel_momentum_Nms", "final wheel momentum", "N m s"),
    ("min_base_client_distance_m", "min distance base box to client box", "m"),
    ("min_clearance_m", "min clearance, any servicer body to the client and arm to base", "m"),
    ("post_grasp_stack_settling_time_s", "stack at rest after grasp (client < 0.01 deg/s and < 1 mm/s)", "s"),
    ("post_grasp_peak_body_angular_momentum_Nms", "peak body angular momentum (total minus wheels), post-grasp", "N m s"),
    ("final_body_angular_momentum_Nms", "final body angular momentum (total minus wheels)", "N m s"),
    ("approach_min_manipulability", "min manipulability, approach", "-"),
    ("approach_final_manipulability", "manipulability at the end of the approach", "-"),
    ("force_qp_failures", "force-limit QP failures", "-"),
    ("torque_qp_failures", "torque-distribution QP failures", "-"),
    ("force_qp_solves", "force-limit QP solves", "-"),
    ("torque_qp_solves", "torque-distribution QP solves", "-"),
    ("sim_time_s", "simulated time", "s"),
    ("wall_time_s", "wall time", "s"),
    ("realtime_factor", "simulated s per wall s", "-"),
]
_SKIP_KEYS = {"outcome", "captured"}


def _fmt(v) -> str:
    if v is None:
        return "&ndash;"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "&ndash;"
        if v == 0:
            return "0"
        return f"{v:.3g}" if 1e-3 <= abs(v) < 1e5 else f"{v:.2e}"
    if isinstance(v, (list, tuple)):
        return ", ".join(_fmt(x) for x in v)
    return html.escape(str(v))


def _size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n} B"


def _v(v) -> str:
    """Scenario values: up to 6 significant digits (inputs, not results)."""
    if isinstance(v, float) and math.isfinite(v):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return ", ".join(_v(x) for x in v)
    return _fmt(v)


def _read_json(path: Path) -> tuple[dict | None, str | None]:
    if not path.is_file():
        return None, "missing"
    try:
        return json.loads(path.read_text()), None
    except (OSError, ValueError) as e:
        return None, f"unreadable ({type(e).__name__}: {e})"


def _img(path: Path, alt: str, cls: str = "") -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img class="{cls}" alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _missing(name: str, why: str = "not in the run folder") -> str:
    return f'<div class="missing"><b>{html.escape(name)}</b>: {html.escape(why)}</div>'


def _get(d: dict, *keys, default=None):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def _scene_masses(run_dir: Path) -> dict | None:
    """Masses from scene.xml (kg): base (with the arm mount), arm links, wheels, client."""
    p = run_dir / "scene.xml"
    if not p.is_file():
        return None
    try:
        import mujoco

        m = mujoco.MjModel.from_xml_string(p.read_text())
    except Exception:  # noqa: BLE001 - a broken scene must not stop the report
        return None
    out = {"base": 0.0, "arm": 0.0, "wheels": 0.0, "client": 0.0}
    for b in range(1, m.nbody):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or ""
        mass = float(m.body_mass[b])
        if name.startswith("link"):
            out["arm"] += mass
        elif name.startswith("wheel"):
            out["wheels"] += mass
        elif name in out:
            out[name] += mass
    return out


def _kv_table(rows: list[tuple[str, str]]) -> str:
    body = "".join(f"<tr><th>{html.escape(k)}</th><td>{v}</td></tr>" for k, v in rows)
    return f'<table class="kv">{body}</table>'


def _scenario_section(run_dir: Path, scen: dict | None, scen_err: str | None, problems: list[str]) -> tuple[str, str]:
    spec = (scen or {}).get("spec") or {}
    name = spec.get("name")
    desc = spec.get("description", "")
    if not spec:
        problems.append(f"scenario.json {scen_err or 'has no spec'}")
        toml = run_dir / "scenario.toml"
        if toml.is_file():
            try:
                import tomllib

                t = tomllib.loads(toml.read_text())
                name, desc = t.get("name"), t.get("description", "")
            except (OSError, ValueError):
                pass
    name = name or run_dir.name
    parts = [f"<h2>Scenario <span class=\"tag\">{html.escape(str(name))}</span></h2>",
             f"<p class=\"desc\">{html.escape(str(desc))}</p>" if desc else ""]
    if not spec:
        parts.append(_missing("scenario.json", scen_err or "no spec") + "<p>Masses and assumptions unknown.</p>")
        return "".join(parts), str(name)
    sv, cl, ini = spec.get("servicer", {}), spec.get("client", {}), spec.get("initial", {})
    wheels = sv.get("wheels", {})
    masses = _scene_masses(run_dir)
    mrows = [("servicer base", f"{_v(_get(sv, 'base', 'mass_kg'))} kg"
              + (f" (model: {masses['base']:.1f} kg with the arm mount)" if masses else "")),
             ("arm (7 links)", f"{masses['arm']:.1f} kg" if masses else "&ndash; (scene.xml missing)"),
             ("reaction wheels", f"{_v(wheels.get('count'))} &times; {_v(wheels.get('mass_kg'))} kg"),
             ("client (controller's model)", f"{_v(cl.get('mass_kg'))} kg, principal MOI {_v(cl.get('principal_moi_kg_m2'))} kg m&sup2;")]
    pc = {k: v for k, v in ((spec.get("plant") or {}).get("client") or {}).items() if v is not None}
    pcl = {**cl, **pc}
    mrows.append(("client (plant)", (f"{_v(pcl.get('mass_kg'))} kg, principal MOI {_v(pcl.get('principal_moi_kg_m2'))} kg m&sup2;"
                                     f", CoM offset ({_v(pcl.get('com_offset_m', [0.0, 0.0, 0.0]))}) m"
                                     + (f" &mdash; differs from the controller's in {html.escape(', '.join(sorted(pc)))}"
                                        if pc else " &mdash; the same as the controller's"))))
    if masses:
        mrows.append(("servicer total", f"{masses['base'] + masses['arm'] + masses['wheels']:.1f} kg"))
    parts.append("<h3>Masses</h3>" + _kv_table(mrows))
    sim, cap, appr, qp = spec.get("simulation", {}), spec.get("capture", {}), spec.get("approach", {}), spec.get("qp", {})
    thr = sv.get("thrusters", {})
    arows = [
        ("client motion at start", f"spin {_v(ini.get('client_spin_rate_deg_s'))} deg/s about client axis "
                                   f"({_v(ini.get('client_spin_axis'))}), velocity ({_v(ini.get('client_velocity_m_s'))}) m/s"),
        ("servicer at start", f"at rest; joints ({_v(ini.get('joint_angles_deg'))}) deg"),
        ("end effector / grasp at start", f"E at ({_v(ini.get('ee_position_m'))}) m, "
                                          f"G at ({_v(ini.get('client_grasp_position_m'))}) m (world)"),
        ("approach", f"{_v(appr.get('duration_s'))} s, nullspace target joints ({_v(appr.get('grasp_joint_angles_deg'))}) deg"),
        ("capture when", f"|E &minus; G| &lt; {_v(cap.get('position_tolerance_m'))} m, "
                         f"angle &lt; {_v(cap.get('orientation_tolerance_deg'))} deg, relative speed &lt; "
                         f"{_v(cap.get('velocity_tolerance_m_s'))} m/s and "
                         f"{_v(cap.get('angular_velocity_tolerance_deg_s'))} deg/s, within "
                         f"{_v(cap.get('window_s'))} s after the approach"),
        ("interaction limit F_c,max", f"({_v(qp.get('F_c_max'))}) N, N m (end-effector axes)"),
        ("thruster limits", f"force ({_v(thr.get('force_limit_N'))}) N, torque ({_v(thr.get('torque_limit_Nm'))}) N m"
                            + (f"; QP thruster torque cap ({_v(qp.get('tau_b_max_Nm'))}) N m" if qp.get('tau_b_max_Nm') else "")),
        ("reaction wheels", f"{_html(wheels.get('layout'))}, {_v(wheels.get('elevation_deg'))} deg elevation, "
                            f"torque &le; {_v(wheels.get('torque_limit_Nm'))} N m, speed &le; "
                            f"{_v(wheels.get('speed_limit_rad_s'))} rad/s"),
        ("QPs", f"force limit: {_v(qp.get('force'))} ({_html(qp.get('force_model'))}), "
                f"torque distribution: {_v(qp.get('torque'))}"),
        ("simulation", f"{_v(sim.get('duration_s'))} s, control period {_v(sim.get('control_period_s'))} s, "
                       f"{_html(sim.get('integrator'))}, grasp weld time constant {_v(sim.get('weld_time_constant_s'))} s; "
                       "zero gravity, MuJoCo contacts between servicer and client and arm vs base (the grasp is a weld); "
                       f"on collision: {_html((spec.get('contact') or {}).get('on_collision', 'stop'))}"),
    ]
    ov = (scen or {}).get("overrides") or {}
    if ov:
        arows.append(("overrides", html.escape(json.dumps(ov))))
    parts.append("<h3>Key assumptions</h3>" + _kv_table(arows))
    return "".join(parts), str(name)


def _html(v) -> str:
    return "&ndash;" if v is None else html.escape(str(v))


def _outcome_section(run_dir: Path, metrics: dict | None, m_err: str | None) -> str:
    st = run_dir / "STATUS"
    status = st.read_text().strip() if st.is_file() else "unknown (no STATUS file)"
    parts = ["<h2>Outcome</h2>"]
    if metrics is None:
        parts.append(_missing("metrics.json", m_err or "missing"))
        parts.append(_kv_table([("run status", html.escape(status))]))
        return "".join(parts)
    outcome = str(metrics.get("outcome", "unknown"))
    cls = "good" if outcome == "captured" else "bad"
    rows = [("outcome", f'<span class="badge {cls}">{html.escape(outcome)}</span>'),
            ("run status", html.escape(status))]
    if metrics.get("capture_time_s") is not None:
        rows.append(("grasp at", f"t = {_fmt(metrics.get('capture_time_s'))} s"))
    if metrics.get("post_grasp_settling_time_s") is not None:
        rows.append(("joints settled", f"{_fmt(metrics.get('post_grasp_settling_time_s'))} s after the grasp"))
    elif metrics.get("captured"):
        rows.append(("joints settled", '<span class="badge bad">not settled within the run</span>'))
    if metrics.get("post_grasp_stack_settling_time_s") is not None:
        rows.append(("stack at rest", f"{_fmt(metrics.get('post_grasp_stack_settling_time_s'))} s after the grasp; body momentum "
                                      f"{_fmt(metrics.get('final_body_angular_momentum_Nms'))} N m s at the end, "
                                      f"{_fmt(metrics.get('post_grasp_peak_body_angular_momentum_Nms'))} at its peak"))
    elif metrics.get("captured"):
        rows.append(("stack at rest", '<span class="badge bad">not settled within the run</span> (body momentum '
                                      f"{_fmt(metrics.get('final_body_angular_momentum_Nms'))} of "
                                      f"{_fmt(metrics.get('post_grasp_peak_body_angular_momentum_Nms'))} N m s at the end)"))
    if metrics.get("min_clearance_m") is not None:
        margin = metrics.get("clearance_margin_m", 0.05)
        ok = metrics["min_clearance_m"] >= margin
        rows.append(("min clearance", f'<span class="badge {"good" if ok else "bad"}" id="clearance">'
                                      f"{_fmt(metrics['min_clearance_m'])} m</span> ({html.escape(str(metrics.get('min_clearance_pair')))}, "
                                      f"t = {_fmt(metrics.get('min_clearance_time_s'))} s; margin {_fmt(margin)} m)"))
    if metrics.get("collision"):
        c = metrics["collision"]
        rows.append(("collision", f'<span class="badge bad">{html.escape(" / ".join(c.get("bodies", [])))}</span> at t = '
                                  f"{_fmt(c.get('t_s'))} s, penetration {_fmt(c.get('penetration_m'))} m, contact impulse "
                                  f"{_fmt(c.get('contact_impulse_Ns'))} N s"))
    for h in metrics.get("joint_limit_hits") or []:
        rows.append(("joint limit", f'<span class="badge bad">{html.escape(str(h.get("joint")))}</span> at its '
                                    f"{html.escape(str(h.get('side')))} limit from t = {_fmt(h.get('first_t_s'))} s "
                                    f"({_fmt(h.get('steps'))} control steps)"))
    if metrics.get("post_grasp_max_force_ratio") is not None:
        rows.append(("interaction wrench", f"peak {_fmt(metrics.get('post_grasp_max_force_ratio'))} &times; the force limit, "
                                           f"{_fmt(metrics.get('post_grasp_max_torque_ratio'))} &times; the torque limit"))
    if metrics.get("min_base_client_distance_m") is not None:
        rows.append(("closest base–client approach", f"{_fmt(metrics.get('min_base_client_distance_m'))} m"))
    rows.append(("simulated", f"{_fmt(metrics.get('sim_time_s'))} s in {_fmt(metrics.get('wall_time_s'))} s wall time"))
    parts.append(_kv_table(rows))
    return "".join(parts)


def _metrics_section(metrics: dict | None, scenario_name: str) -> str:
    paper = PAPER_TABLE_III.get(scenario_name, {})
    head = (f"<h2>Metrics and the paper's Table III"
            f"{' (' + html.escape(scenario_name.upper()) + ')' if paper else ''}</h2>")
    if metrics is None:
        return head + _missing("metrics.json")
    rows = [(k, lab, unit) for k, lab, unit in METRIC_ROWS if k in metrics]
    known = {k for k, _, _ in METRIC_ROWS} | _SKIP_KEYS
    rows += [(k, k, "") for k in metrics if k not in known]
    body = []
    for k, lab, unit in rows:
        v, pv = metrics.get(k), paper.get(k)
        cls = ' class="paper"' if pv is not None else ""
        body.append(f"<tr{cls}><td>{html.escape(lab)}</td><td class=\"u\">{html.escape(unit)}</td>"
                    f"<td class=\"n\">{_fmt(v)}</td><td class=\"n\">{_fmt(pv) if pv is not None else ''}</td></tr>")
    note = ("<p class=\"note\">Rows with a paper value are the four metrics of Table III. "
            "The paper's values come from its own simulator; this run's come from the MuJoCo plant of this package.</p>"
            if paper else f"<p class=\"note\">No Table III values for scenario {html.escape(scenario_name)!s}.</p>")
    return (head + '<table class="metrics" id="metrics-table"><thead><tr><th>metric</th><th>unit</th><th>this run</th>'
            f"<th>paper Table III</th></tr></thead><tbody>{''.join(body)}</tbody></table>{note}")


def _verdict_section(metrics: dict | None, scenario_name: str, scen: dict | None) -> str:
    """The run's pass/fail verdict against the paper's claims (:mod:`.verdict`), with the limits."""
    from ..analysis.verdict import overall, paper_verdict

    if metrics is None:
        return ""
    qp = _get(scen or {}, "spec", "qp", default={}) or {}
    checks = paper_verdict(metrics, scenario_name, tau_b_max=qp.get("tau_b_max_Nm"),
                           force_qp=bool(qp.get("force", True)), torque_qp=bool(qp.get("torque", True)))
    body = []
    for c in checks:
        cls = {True: "good", False: "bad", None: ""}[c.passed]
        word = f'<span class="badge {cls}">{c.word}</span>' if cls else c.word
        val = "" if c.value is None and c.limit is None else f"{_fmt(c.value)} (limit {_fmt(c.limit)} {html.escape(c.unit)})"
        why = f" <span class=\"note\">[{html.escape(c.why)}]</span>" if c.why and c.passed is not True else ""
        body.append(f"<tr><td>{word}</td><td>{html.escape(c.claim)}</td><td class=\"n\">{val}</td><td>{why}</td></tr>")
    return (f'<h2>Verdict against the paper\'s claims: {html.escape(overall(checks))}</h2>'
            f'<table class="metrics" id="verdict-table"><tbody>{"".join(body)}</tbody></table>'
            '<p class="note">n/a: the claim does not apply to this run (its QP off, no capture, a scenario '
            'without a Table III column, or a run that ended too early to tell).</p>')


def _figure_cell(run_dir: Path, fname: str, alt: str, cls: str, caption: str) -> str:
    """One linked picture of the run folder with its caption (HTML), or the missing-file note."""
    p = run_dir / fname
    if not p.is_file():
        return f"<figure>{_missing(fname)}</figure>"
    return f'<figure><a href="{fname}">{_img(p, alt, cls)}</a><figcaption>{caption}</figcaption></figure>'


def _figures_section(run_dir: Path) -> str:
    cells = [_figure_cell(run_dir, f, c, "fig", f'{html.escape(c)} &middot; <a href="{f}">{f}</a>') for f, c in FIGURES]
    return f'<h2>Figures</h2><div class="figs">{"".join(cells)}</div>'


def _snapshots_section(run_dir: Path) -> str:
    cells = [_figure_cell(run_dir, f, "snapshot " + label, "snap", f'<a href="{f}">{f}</a>') for f, label in SNAPSHOTS]
    return ("<h2>Snapshots (paper Fig. 5, top row)</h2>"
            "<p class=\"note\">Same camera for the three; the inset is a close-up of the end effector.</p>"
            f'<div class="snaps">{"".join(cells)}</div>')


def _replay_section(run_dir: Path) -> str:
    p = run_dir / "replay.html"
    head = "<h2>3-D replay</h2>"
    if not p.is_file():
        return head + _missing("replay.html")
    n = p.stat().st_size
    link = f'<p><a href="replay.html">Open replay.html on its own</a> ({_size(n)}).</p>'
    if n > EMBED_REPLAY_MAX_BYTES:
        return head + link + f"<p class=\"note\">Not embedded: larger than {_size(EMBED_REPLAY_MAX_BYTES)}.</p>"
    doc = html.escape(p.read_text(encoding="utf-8"), quote=True)
    return (head + link + f'<iframe class="replay" title="3-D replay" sandbox="allow-scripts" srcdoc="{doc}"></iframe>')


def _files_section(run_dir: Path, report_name: str) -> str:
    rows: dict[str, str] = {}
    for f in run_dir.iterdir():
        if f.name.endswith(".tmp") or f.name == report_name:
            continue
        n = html.escape(f.name)
        if f.is_dir():
            rows[f.name] = f'<tr><td><a href="{n}/">{n}/</a></td><td class="n">folder</td></tr>'
        else:
            rows[f.name] = f'<tr><td><a href="{n}">{n}</a></td><td class="n">{_size(f.stat().st_size)}</td></tr>'
    rows[report_name] = f'<tr><td><a href="{report_name}">{report_name}</a></td><td class="n">this page</td></tr>'
    body = "".join(rows[k] for k in sorted(rows))
    return f'<h2>Files of the run folder</h2><table class="files" id="files-table">{body}</table>'


def report_html(run_dir: str | Path) -> str:
    """The text of ``report.html`` for ``run_dir`` (see module docstring)."""
    run_dir = Path(run_dir)
    problems: list[str] = []
    scen, scen_err = _read_json(run_dir / "scenario.json")
    metrics, m_err = _read_json(run_dir / "metrics.json")
    missing = [f for f in EXPECTED if not (run_dir / f).is_file()]
    scen_html, name = _scenario_section(run_dir, scen, scen_err, problems)
    if m_err and m_err != "missing":
        problems.append(f"metrics.json {m_err}")
    st = run_dir / "STATUS"
    status = st.read_text().strip() if st.is_file() else None
    if status is not None and status != "complete" and not status.startswith("complete: "):
        problems.append(f"run status: {status}")
    notice = ""
    if missing or problems:
        items = "".join(f"<li>{html.escape(x)}</li>" for x in problems)
        if missing:
            items = f"<li>missing: {html.escape(', '.join(missing))}</li>" + items
        notice = f'<div class="warn" id="missing-files"><b>This run folder is incomplete:</b><ul>{items}</ul></div>'
    stamp = time.strftime("%Y-%m-%d %H:%M")
    title = f"orbitgrasp run report: {name} ({run_dir.name})"
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{html.escape(title)}</title>
<style>
  body {{ margin: 0; background: #f4f6f9; color: #1b2230; font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; }}
  main {{ max-width: 1320px; margin: 0 auto; padding: 18px 22px 40px; }}
  header h1 {{ font-size: 22px; margin: 0 0 2px; }}
  header .meta {{ color: #5d6777; font-size: 12.5px; }}
  h2 {{ font-size: 17px; margin: 22px 0 8px; border-bottom: 2px solid #d7dde6; padding-bottom: 3px; }}
  h3 {{ font-size: 14px; margin: 12px 0 4px; color: #3a4558; }}
  .tag {{ background: #2b5aa8; color: #fff; border-radius: 5px; padding: 1px 8px; font-size: 14px; }}
  .desc {{ margin: 4px 0 8px; }}
  .cols {{ display: grid; grid-template-columns: minmax(0, 1fr) minmax(0, 1fr); gap: 26px; }}
  @media (max-width: 1000px) {{ .cols {{ grid-template-columns: 1fr; }} }}
  section.card {{ background: #fff; border: 1px solid #dde2ea; border-radius: 8px; padding: 4px 16px 14px; }}
  table {{ border-collapse: collapse; width: 100%; font-size: 13px; }}
  table.kv th {{ text-align: left; vertical-align: top; font-weight: 600; color: #3a4558; padding: 3px 10px 3px 0; width: 31%; }}
  table.kv td {{ padding: 3px 0; }}
  table.metrics th, table.metrics td, table.files td {{ padding: 3px 8px; border-bottom: 1px solid #e6e9ef; }}
  table.metrics th {{ text-align: left; background: #eef1f6; }}
  table.metrics tr.paper td {{ background: #fff7e0; font-weight: 600; }}
  td.n {{ text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }}
  td.u {{ color: #5d6777; white-space: nowrap; }}
  .note {{ color: #5d6777; font-size: 12.5px; }}
  .badge {{ border-radius: 10px; padding: 1px 9px; color: #fff; font-weight: 600; }}
  .badge.good {{ background: #23883a; }} .badge.bad {{ background: #b33a2b; }}
  .missing {{ background: #fdecea; border: 1px dashed #d58a80; color: #7a2a20; padding: 8px 10px; border-radius: 6px; margin: 6px 0; }}
  .warn {{ background: #fff4d6; border: 1px solid #e6c45c; padding: 6px 12px; border-radius: 6px; margin-top: 12px; }}
  .warn ul {{ margin: 4px 0; }}
  figure {{ margin: 8px 0; }}
  figcaption {{ font-size: 12.5px; color: #5d6777; }}
  img.fig {{ width: 100%; height: auto; border: 1px solid #dde2ea; background: #fff; }}
  .figs {{ display: grid; grid-template-columns: minmax(0, 3fr) minmax(0, 2fr); gap: 14px; align-items: start; }}
  @media (max-width: 1000px) {{ .figs {{ grid-template-columns: 1fr; }} }}
  .snaps {{ display: grid; grid-template-columns: repeat(3, minmax(0, 1fr)); gap: 10px; }}
  img.snap {{ width: 100%; height: auto; border: 1px solid #dde2ea; background: #fff; }}
  iframe.replay {{ width: 100%; height: 760px; border: 1px solid #c3cad6; border-radius: 6px; background: #10141c; }}
  table.files {{ width: auto; min-width: 420px; }}
  a {{ color: #1f5fd6; }}
</style>
</head>
<body>
<main>
<header><h1>orbitgrasp run report &mdash; {html.escape(name)}</h1>
<div class="meta">run folder <code>{html.escape(str(run_dir.resolve()))}</code> &middot; report written {stamp}</div>{notice}</header>
<div class="cols">
<section class="card">{scen_html}{_outcome_section(run_dir, metrics, m_err)}</section>
<section class="card">{_metrics_section(metrics, name)}{_verdict_section(metrics, name, scen)}</section>
</div>
<section>{_snapshots_section(run_dir)}</section>
<section>{_replay_section(run_dir)}</section>
<section>{_figures_section(run_dir)}</section>
<section>{_files_section(run_dir, "report.html")}</section>
</main>
</body>
</html>
"""


def write_report(run_dir: str | Path) -> Path:
    """Write ``run_dir/report.html`` (see module docstring) and return its path.

    Works on incomplete folders: whatever is missing is named in the page.

    Raises:
        FileNotFoundError: if ``run_dir`` is not a folder.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: not a folder")
    return write_text(run_dir / "report.html", report_html(run_dir))
