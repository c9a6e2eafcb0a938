"""A self-contained, interactive 3-D replay of a run: ``replay.html``.

:func:`write_replay` turns a run folder into ONE HTML file that any browser opens offline:
the servicer base (translucent: the reaction wheels are inside it), the arm links, the tool and
gripper, the four wheels, the client with its grasp handle, the desired end-effector frame
E_d (an RGB = x y z triad), the grasp frame G and, after the grasp, the interaction force
``F_c`` (that the client exerts on the end effector) as an arrow at the end effector with its
value (scale from :func:`arrow_scale`, 5 cm per N for the SIM run, given in the legend). A
timeline slider with the grasp marked, play/pause, speed, the current time and the mission
phase; drag to orbit, wheel to zoom, shift- or right-drag to pan; keys: space, arrows, Home,
End; ``replay.html#t=20.5`` opens at t = 20.5 s (``#t=20&play`` plays from there,
``#t=20.1&closeup`` centres on the gripper). Inertial
(world) axes; equal scales on all axes (a camera, not a plot).

Why a hand-written Canvas-2D renderer and not plotly (or WebGL):

* size: the page carries its own code, about 20 kB; plotly's bundle alone is 3.5 MB more to
  inline into every replay (and again into the report that embeds it);
* speed: the geometry (about 2,500 polygons, in body frames) is sent once and each frame is
  only 13 body poses, transformed in the browser; plotly animations re-send and re-triangulate
  every mesh per frame, which stutters at 2,600 frames;
* robustness: Canvas 2D draws everywhere, including headless browsers, remote desktops and
  machines without a GPU or with WebGL blocked, where a WebGL page shows nothing;
* control: exact equal aspect, custom triads, force arrow and labels, no third-party API churn.

Depth is handled by the painter's algorithm (faces sorted by mean depth, back faces of opaque
convex geoms culled; flat faces are pre-split into small cells, see
:mod:`orbitgrasp.viz.scene3d`), which is exact enough for these convex, mostly separated
bodies.

Data layout (the ``<script type="application/json" id="replay-data">`` block): body names,
frame times and per-frame body poses (positions ``(F, B, 3)``, quaternions ``(F, B, 4)``
``x y z w``, as in ``bodies.parquet``) as base64 little-endian float32; the meshes in body
frames; per-frame desired end-effector pose, phase and world-axes interaction wrench sampled
from ``log.parquet`` at the frame times. :func:`replay_frames` returns exactly these arrays
(decoded), for tests and other tools. The SIM run (130 s at 20 Hz, 2,600 frames) gives a file
of about 1.5 MB.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

import numpy as np

from ..runio import write_text
from ..analysis.logio import read_log
from .scene3d import SceneMesh, default_camera, load_scene_mesh, world_vertices

FORCE_SCALE_M_PER_N = 0.02  # arrow scale when the run has no force (no grasp)
TORQUE_SCALE_M_PER_NM = 0.02
ARROW_MAX_LENGTH_M = 0.6  # the arrow scale is the nicest one that keeps the run's peak below this
_NICE_SCALES = (0.001, 0.002, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1, 0.2, 0.5, 1.0)
TRIAD_LENGTH_M = 0.15


def arrow_scale(peak: float, default: float) -> float:
    """Metres per unit for an arrow whose largest value over the run is ``peak``: the largest
    of 1, 2, 3, 5 x 10^k mm that keeps it at most :data:`ARROW_MAX_LENGTH_M` long."""
    if not (peak > 0 and math.isfinite(peak)):
        return default
    ok = [s for s in _NICE_SCALES if s * peak <= ARROW_MAX_LENGTH_M]
    return ok[-1] if ok else _NICE_SCALES[0]


def _b64(a: np.ndarray, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<")).tobytes()).decode("ascii")


def _nearest(t_src: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the sample of ``t_src`` (increasing) nearest to each of ``t``."""
    i = np.clip(np.searchsorted(t_src, t), 1, len(t_src) - 1)
    left = t_src[i - 1]
    right = t_src[i]
    return np.where(np.abs(t - left) <= np.abs(right - t), i - 1, i)


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v (T, 3)`` by unit quaternions ``q (T, 4)`` (x, y, z, w)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    u, w = q[:, :3], q[:, 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def replay_frames(run_dir: str | Path) -> dict:
    """The per-frame data that :func:`write_replay` embeds, decoded (float32 as in the file).

    Keys: ``bodies`` (list of names, the order of the pose arrays), ``t`` (F,), ``positions``
    (F, B, 3), ``quaternions`` (F, B, 4, x y z w), ``phase`` (F,) 0 = approach, 1 = post-grasp,
    ``ee_position_des`` (F, 3), ``ee_quaternion_des`` (F, 4), ``force_world`` (F, 3) and
    ``torque_world`` (F, 3): ``F_c`` rotated to world axes (zero before the grasp),
    ``thrusters`` (names of the on/off thrusters' sites ``thr_<name>`` of ``scene.xml``, empty
    for ideal thrusters) and ``thrusters_firing`` (F, N) 0/1: the thruster was open at some log
    row since the previous frame (a pulse of 20 ms shows in the 50 ms frame it falls in), and
    ``has_log`` (whether ``log.parquet`` was there; without it the desired frame and force are
    NaN / zero).

    Raises:
        FileNotFoundError: without ``bodies.parquet``.
        ValueError: if a body of ``scene.xml`` has no pose columns.
    """
    run_dir = Path(run_dir)
    bpath = run_dir / "bodies.parquet"
    if not bpath.is_file():
        raise FileNotFoundError(f"{bpath}: missing (runs written with body poses have it)")
    poses, _ = read_log(bpath)
    t = np.asarray(poses["t"], dtype=np.float64)
    names = [k[:-2] for k in poses if k.endswith(".p")]
    scene = run_dir / "scene.xml"
    if scene.is_file():
        mesh = load_scene_mesh(run_dir)
        missing = [b for b in mesh.bodies if f"{b}.p" not in poses]
        if missing:
            raise ValueError(f"{bpath}: no poses for bodies {missing} of scene.xml")
        names = mesh.bodies + [b for b in names if b not in mesh.bodies]
    F, B = len(t), len(names)
    pos = np.stack([poses[f"{b}.p"] for b in names], axis=1).astype(np.float32) if B else np.zeros((F, 0, 3), np.float32)
    quat = np.stack([poses[f"{b}.q"] for b in names], axis=1).astype(np.float32) if B else np.zeros((F, 0, 4), np.float32)
    out = {"bodies": names, "t": t.astype(np.float32), "positions": pos, "quaternions": quat}
    lpath = run_dir / "log.parquet"
    phase = np.zeros(F, dtype=np.uint8)
    pd = np.full((F, 3), np.nan, dtype=np.float32)
    qd = np.full((F, 4), np.nan, dtype=np.float32)
    fw = np.zeros((F, 3), dtype=np.float32)
    tw = np.zeros((F, 3), dtype=np.float32)
    has_log = False
    if lpath.is_file() and F:
        log, _ = read_log(lpath)
        lt = log["t"]
        if len(lt) >= 2:
            has_log = True
            i = _nearest(lt, t)
            if "post_grasp" in log:
                phase = (log["post_grasp"][i] > 0.5).astype(np.uint8)
            if "ee_position_des" in log:
                pd = log["ee_position_des"][i].astype(np.float32)
            if "ee_quaternion_des" in log:
                qd = log["ee_quaternion_des"][i].astype(np.float32)
            if "F_c" in log and "ee_quaternion" in log:
                Fc = log["F_c"][i]
                qe = log["ee_quaternion"][i]
                on = phase[:, None] > 0
                fw = np.where(on, _quat_rotate(qe, Fc[:, :3]), 0.0).astype(np.float32)
                tw = np.where(on, _quat_rotate(qe, Fc[:, 3:6]), 0.0).astype(np.float32)
    thr = [k for k in (mesh.sites if scene.is_file() else {}) if k.startswith("thr_")]
    firing = np.zeros((F, len(thr)), dtype=np.uint8)
    if has_log and thr and "thrust" in log and np.shape(log["thrust"])[1:] == (len(thr),):
        # the rows of frame f: those after frame f-1's time, up to frame f's
        start = np.searchsorted(lt, np.concatenate([[-np.inf], t[:-1]]), side="right")
        stop = np.searchsorted(lt, t, side="right")
        on = np.nan_to_num(np.asarray(log["thrust"], float)) > 0
        csum = np.concatenate([np.zeros((1, len(thr)), np.int64), np.cumsum(on, axis=0)])
        firing = (csum[np.maximum(stop, start)] - csum[start] > 0).astype(np.uint8)
    out.update(phase=phase, ee_position_des=pd, ee_quaternion_des=qd, force_world=fw, torque_world=tw,
               thrusters=thr, thrusters_firing=firing, has_log=has_log)
    return out


def _mesh_payload(mesh: SceneMesh) -> dict:
    lens = np.array([len(f) for f in mesh.faces], dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(lens)]).astype(np.uint32)
    idx = np.concatenate(mesh.faces) if mesh.faces else np.zeros(0, np.int64)
    translucent_geoms = {int(g) for g, c in zip(mesh.face_geom, mesh.face_color) if mesh.colors[c, 3] < 0.999}
    esel = np.array([int(g) in translucent_geoms for g in mesh.edge_geom], dtype=bool)
    edge_col = [int(mesh.face_color[np.flatnonzero(mesh.face_geom == g)[0]]) for g in mesh.edge_geom[esel]]
    return {
        "vertices": _b64(mesh.vertices, "f4"),
        "vertex_body": _b64(mesh.vertex_body, "u1"),
        "face_index": _b64(idx, "u4"),
        "face_start": _b64(start, "u4"),
        "face_color": _b64(mesh.face_color, "u1"),
        "colors": np.round(mesh.colors, 4).tolist(),
        "edges": _b64(mesh.edges[esel].reshape(-1, 6), "f4"),
        "edge_body": _b64(mesh.edge_body[esel], "u1"),
        "edge_color": edge_col,
        "sites": {k: {"body": b, "p": np.round(p, 6).tolist(), "R": np.round(R, 8).tolist()}
                  for k, (b, p, R) in mesh.sites.items()},
    }


def _legend(mesh: SceneMesh) -> list[dict]:
    """Colour chips: (label, rgba) for the main parts."""
    by_name = {n: i for i, n in enumerate(mesh.geom_names)}
    items = []

    def add(label, geom=None, body=None):
        sel = None
        if geom is not None and geom in by_name:
            sel = np.flatnonzero(mesh.face_geom == by_name[geom])
        elif body is not None and body in mesh.bodies:
            bi = mesh.bodies.index(body)
            vb = mesh.vertex_body
            sel = [k for k, f in enumerate(mesh.faces) if vb[f[0]] == bi]
        if sel is not None and len(sel):
            items.append({"label": label, "rgba": np.round(mesh.colors[mesh.face_color[sel[0]]], 3).tolist()})

    add("servicer base (translucent)", geom="base")
    add("arm links", body="link2")
    add("tool and gripper", body="link7")
    add("reaction wheels", body="wheel1")
    add("client", geom="client")
    add("grasp handle", geom="handle")
    if any(k.startswith("thr_") for k in mesh.sites):  # on/off thrusters: the plume of an open valve
        items.append({"label": "thruster plume (valve open)", "rgba": [1.0, 0.353, 0.078, 0.85]})
    return items


def _bounds(mesh: SceneMesh, frames: dict) -> tuple[list[float], float]:
    F = len(frames["t"])
    if F == 0 or len(mesh.vertices) == 0:
        return [0.0, 0.0, 0.0], 3.0
    from ..spatial import rotation_from_quat_xyzw

    pts = []
    for k in np.unique(np.linspace(0, F - 1, min(F, 40)).astype(int)):
        poses = {b: (rotation_from_quat_xyzw(frames["quaternions"][k, i].astype(float)), frames["positions"][k, i])
                 for i, b in enumerate(frames["bodies"])}
        pts.append(world_vertices(mesh, poses))
    pts = np.vstack(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c = (lo + hi) / 2
    r = float(np.linalg.norm(hi - lo) / 2)
    return c.round(4).tolist(), max(r, 0.5)


def _camera(mesh: SceneMesh, frames: dict, capture_time: float | None) -> dict:
    from ..spatial import rotation_from_quat_xyzw

    F = len(frames["t"])
    if F == 0:
        return {"elev": 22.0, "azim": -60.0}
    k = int(np.argmin(np.abs(frames["t"] - capture_time))) if capture_time is not None else 0
    poses = {b: (rotation_from_quat_xyzw(frames["quaternions"][k, i].astype(float)), frames["positions"][k, i].astype(float))
             for i, b in enumerate(frames["bodies"])}
    return default_camera(mesh, poses)


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def replay_payload(run_dir: str | Path) -> dict:
    """The JSON object embedded in ``replay.html`` (arrays base64-encoded)."""
    run_dir = Path(run_dir)
    fr = replay_frames(run_dir)
    mesh = load_scene_mesh(run_dir)
    metrics = _read_json(run_dir / "metrics.json")
    scen = _read_json(run_dir / "scenario.json")
    spec = scen.get("spec", {})
    capture = metrics.get("capture_time_s")
    if capture is None and fr["phase"].any():
        capture = float(fr["t"][int(np.argmax(fr["phase"] > 0))])
    centre, radius = _bounds(mesh, fr)
    F_c_max = (spec.get("qp") or {}).get("F_c_max")
    return {
        "format": "orbitgrasp-replay-1",
        "scenario": spec.get("name") or metrics.get("scenario") or run_dir.name,
        "description": spec.get("description", ""),
        "run": run_dir.name,
        "outcome": metrics.get("outcome", "unknown"),
        "capture_time": capture,
        "F_c_max": F_c_max,
        "has_log": fr["has_log"],
        "bodies": fr["bodies"],
        "frames": len(fr["t"]),
        "t": _b64(fr["t"], "f4"),
        "positions": _b64(fr["positions"], "f4"),
        "quaternions": _b64(fr["quaternions"], "f4"),
        "phase": _b64(fr["phase"], "u1"),
        "ee_position_des": _b64(fr["ee_position_des"], "f4"),
        "ee_quaternion_des": _b64(fr["ee_quaternion_des"], "f4"),
        "force_world": _b64(fr["force_world"], "f4"),
        "torque_world": _b64(fr["torque_world"], "f4"),
        "thrusters": fr["thrusters"],
        "thrusters_firing": _b64(fr["thrusters_firing"], "u1"),
        "mesh": _mesh_payload(mesh),
        "legend": _legend(mesh),
        "camera": {**_camera(mesh, fr, capture), "target": centre, "radius": radius},
        "force_scale": arrow_scale(float(np.max(np.linalg.norm(fr["force_world"], axis=1), initial=0.0)), FORCE_SCALE_M_PER_N),
        "torque_scale": arrow_scale(float(np.max(np.linalg.norm(fr["torque_world"], axis=1), initial=0.0)),
                                    TORQUE_SCALE_M_PER_NM),
        "triad_length": TRIAD_LENGTH_M,
    }


def decode_payload(payload: dict) -> dict:
    """Inverse of the encoding in :func:`replay_payload`, for the per-frame arrays (tests)."""
    F, B = int(payload["frames"]), len(payload["bodies"])

    def arr(key, dtype, shape):
        return np.frombuffer(base64.b64decode(payload[key]), dtype=np.dtype(dtype).newbyteorder("<")).reshape(shape)

    return {
        "bodies": list(payload["bodies"]),
        "t": arr("t", "f4", (F,)),
        "positions": arr("positions", "f4", (F, B, 3)),
        "quaternions": arr("quaternions", "f4", (F, B, 4)),
        "phase": arr("phase", "u1", (F,)),
        "ee_position_des": arr("ee_position_des", "f4", (F, 3)),
        "ee_quaternion_des": arr("ee_quaternion_des", "f4", (F, 4)),
        "force_world": arr("force_world", "f4", (F, 3)),
        "torque_world": arr("torque_world", "f4", (F, 3)),
        "thrusters_firing": arr("thrusters_firing", "u1", (F, len(payload.get("thrusters", [])))),
    }


def read_replay_payload(path: str | Path) -> dict:
    """The JSON object embedded in a ``replay.html`` file."""
    text = Path(path).read_text(encoding="utf-8")
    start_tag = '<script type="application/json" id="replay-data">'
    i = text.index(start_tag) + len(start_tag)
    j = text.index("</script>", i)
    return json.loads(text[i:j])


def _json_for_script(obj) -> str:
    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        if isinstance(x, (np.bool_,)):
            return bool(x)
        return x

    s = json.dumps(clean(obj), separators=(",", ":"), allow_nan=False)
    return s.replace("</", "<\\/").replace("<!--", "<\\!--")


def replay_html(run_dir: str | Path) -> str:
    """The text of ``replay.html`` for ``run_dir``."""
    payload = replay_payload(run_dir)
    title = f"orbitgrasp replay: {payload['scenario']} ({payload['run']})"
    return (_TEMPLATE.replace("__TITLE__", html.escape(title))
            .replace("__DATA__", _json_for_script(payload))
            .replace("__SCRIPT__", _SCRIPT))


def write_replay(run_dir: str | Path) -> Path:
    """Write ``run_dir/replay.html`` (see module docstring) and return its path.

    Needs ``scene.xml`` and ``bodies.parquet``; uses ``log.parquet`` (desired end-effector
    frame, phase, interaction force), ``metrics.json`` and ``scenario.json`` when present.

    Raises:
        FileNotFoundError: without ``scene.xml`` or ``bodies.parquet``.
    """
    run_dir = Path(run_dir)
    for f in ("scene.xml", "bodies.parquet"):
        if not (run_dir / f).is_file():
            raise FileNotFoundError(f"{run_dir / f}: missing (a run folder written by 'orbitgrasp run')")
    return write_text(run_dir / "replay.html", replay_html(run_dir))


_TEMPLATE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>__TITLE__</title>
<style>
  html, body { margin: 0; height: 100%; background: #10141c; color: #dde3ee;
    font: 14px/1.35 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; overflow: hidden; }
  #app { display: flex; flex-direction: column; height: 100%; }
  #top { display: flex; gap: 18px; align-items: baseline; padding: 8px 14px 4px; flex-wrap: wrap; }
  #top h1 { font-size: 16px; margin: 0; font-weight: 600; }
  #top .sub { color: #9aa6b8; font-size: 12.5px; }
  #view { position: relative; flex: 1; min-height: 200px; }
  #cv { position: absolute; inset: 0; width: 100%; height: 100%; cursor: grab; touch-action: none; }
  #cv.drag { cursor: grabbing; }
  #hud { position: absolute; left: 10px; top: 8px; pointer-events: none; font-variant-numeric: tabular-nums; color: #1b2230;
    background: rgba(255,255,255,.72); border-radius: 6px; padding: 4px 10px 6px; }
  #hud .time { font-size: 22px; font-weight: 600; }
  #phase { display: inline-block; padding: 2px 9px; border-radius: 10px; font-size: 13px; font-weight: 600; margin-top: 3px; color: #fff; }
  #phase.approach { background: #2b5aa8; } #phase.post { background: #b5542b; }
  #hud .force { margin-top: 6px; font-size: 13px; color: #8a4a00; white-space: pre; font-weight: 600; }
  #legend { position: absolute; right: 12px; bottom: 30px; background: rgba(255,255,255,.78); color: #1b2230; padding: 7px 10px;
    border-radius: 6px; font-size: 12px; border: 1px solid #c3cad6; }
  #legend div { display: flex; align-items: center; gap: 7px; margin: 2px 0; }
  #legend i { width: 13px; height: 13px; border-radius: 3px; display: inline-block; border: 1px solid #0008; }
  #legend .tri { width: auto; height: auto; border: 0; font-style: normal; font-weight: 700; }
  #help { position: absolute; right: 12px; bottom: 8px; color: #5d6777; font-size: 11.5px; pointer-events: none; text-align: right; }
  #bar { padding: 6px 14px 10px; background: #171c26; border-top: 1px solid #262d3a; }
  #row1 { display: flex; align-items: center; gap: 10px; }
  #track { position: relative; flex: 1; height: 26px; }
  #slider { position: absolute; left: 0; right: 0; top: 4px; width: 100%; margin: 0; accent-color: #5b8def; }
  #grasp-mark { position: absolute; top: 0; width: 2px; height: 26px; background: #ff7a3d; pointer-events: none; }
  #grasp-lbl { position: absolute; top: -1px; font-size: 10.5px; color: #ff9a6a; transform: translateX(4px); pointer-events: none; }
  #row2 { display: flex; gap: 14px; align-items: center; flex-wrap: wrap; margin-top: 4px; font-size: 12.5px; color: #b7c0cf; }
  button, select { background: #263043; color: #e8edf5; border: 1px solid #3a465c; border-radius: 5px; padding: 3px 10px;
    font: inherit; cursor: pointer; }
  button:hover, select:hover { background: #2f3b52; }
  #play { min-width: 74px; font-weight: 600; }
  label { cursor: pointer; user-select: none; }
  #tlabel { min-width: 150px; font-variant-numeric: tabular-nums; text-align: right; }
</style>
</head>
<body>
<div id="app">
  <div id="top"><h1 id="title"></h1><span class="sub" id="subtitle"></span></div>
  <div id="view">
    <canvas id="cv"></canvas>
    <div id="hud"><div class="time" id="tbig">t = 0.00 s</div><div id="phase" class="approach">approach</div>
      <div class="force" id="force"></div></div>
    <div id="legend"></div>
    <div id="help">drag: orbit &middot; shift/right-drag: pan &middot; wheel: zoom &middot; space: play/pause &middot; &larr;/&rarr;: step</div>
  </div>
  <div id="bar">
    <div id="row1">
      <button id="play" title="play / pause (space)">&#9654; play</button>
      <div id="track"><input type="range" id="slider" min="0" max="0" value="0" step="1">
        <div id="grasp-mark" hidden></div><div id="grasp-lbl" hidden>grasp</div></div>
      <span id="tlabel"></span>
    </div>
    <div id="row2">
      <label>speed <select id="speed"><option value="1">1&times;</option><option value="2">2&times;</option>
        <option value="5" selected>5&times;</option><option value="10">10&times;</option><option value="20">20&times;</option></select></label>
      <label>centre on <select id="follow"><option value="scene">scene</option><option value="client">client</option>
        <option value="base">servicer base</option><option value="ee">end effector</option></select></label>
      <label><input type="checkbox" id="persp" checked> perspective</label>
      <label><input type="checkbox" id="showDes" checked> desired EE frame</label>
      <label><input type="checkbox" id="showG"> grasp frame G</label>
      <label><input type="checkbox" id="showForce" checked> force arrow</label>
      <label><input type="checkbox" id="showTorque"> torque arrow</label>
      <label><input type="checkbox" id="showPlumes" checked> thruster plumes</label>
      <label><input type="checkbox" id="showTrail" checked> EE path</label>
      <label><input type="checkbox" id="loop"> loop</label>
      <button id="closeup" title="centre on the end effector and zoom in">gripper close-up</button>
      <button id="reset" title="reset the camera">reset view</button>
    </div>
  </div>
</div>
<script type="application/json" id="replay-data">__DATA__</script>
<script>
__SCRIPT__
</script>
</body>
</html>
"""

_SCRIPT = r"""
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("replay-data").textContent);
  function bytes(s) { const b = atob(s || ""); const u = new Uint8Array(b.length);
    for (let i = 0; i < b.length; i++) u[i] = b.charCodeAt(i); return u; }
  const f32 = s => new Float32Array(bytes(s).buffer);
  const u32 = s => new Uint32Array(bytes(s).buffer);
  const u8 = s => bytes(s);

  const F = D.frames, B = D.bodies.length;
  const T = f32(D.t), POS = f32(D.positions), QUAT = f32(D.quaternions), PHASE = u8(D.phase);
  const PD = f32(D.ee_position_des), QD = f32(D.ee_quaternion_des), FW = f32(D.force_world), TW = f32(D.torque_world);
  const THR = D.thrusters || [], FIRE = THR.length ? u8(D.thrusters_firing) : new Uint8Array(0);
  const M = D.mesh;
  const VL = f32(M.vertices), VB = u8(M.vertex_body), FI = u32(M.face_index), FS = u32(M.face_start), FC = u8(M.face_color);
  const EL = f32(M.edges), EB = u8(M.edge_body);
  const NV = VB.length, NF = FS.length - 1, NE = EB.length;
  const COL = M.colors;
  const site = M.sites || {};

  // ---------- DOM
  const $ = id => document.getElementById(id);
  const cv = $("cv"), ctx = cv.getContext("2d");
  const slider = $("slider"), playBtn = $("play");
  $("title").textContent = "orbitgrasp replay \u2014 " + D.scenario;
  $("subtitle").textContent = (D.description ? D.description + " \u00b7 " : "") + "outcome: " + D.outcome +
    (D.capture_time != null ? " \u00b7 grasp at t = " + D.capture_time.toFixed(2) + " s" : "") +
    " \u00b7 " + F + " frames" + (D.has_log ? "" : " \u00b7 (no log.parquet: no desired frame, no force)");
  slider.max = Math.max(0, F - 1);
  const legend = $("legend");
  function chip(rgba, label) { const d = document.createElement("div"); const i = document.createElement("i");
    i.style.background = "rgba(" + Math.round(rgba[0] * 255) + "," + Math.round(rgba[1] * 255) + "," +
      Math.round(rgba[2] * 255) + "," + Math.max(rgba[3], 0.55) + ")";
    d.appendChild(i); d.appendChild(document.createTextNode(label)); legend.appendChild(d); }
  (D.legend || []).forEach(it => chip(it.rgba, it.label));
  { const d = document.createElement("div");
    d.innerHTML = '<i class="tri" style="color:#d62728">x</i><i class="tri" style="color:#23a023">y</i>' +
      '<i class="tri" style="color:#1f5fd6">z</i> frames: E_d desired EE, G grasp, W world';
    legend.appendChild(d);
    const e = document.createElement("div");
    e.innerHTML = '<i style="background:#ff8c00"></i>F_c (client on EE): ' + +(D.force_scale * 100).toPrecision(2) +
      ' cm/N';
    e.title = "force the client exerts on the end effector, world axes; the torque arrow (optional, purple) is " +
      +(D.torque_scale * 100).toPrecision(2) + " cm per N m";
    legend.appendChild(e); }
  const T0 = F ? T[0] : 0, T1 = F ? T[F - 1] : 0;
  if (D.capture_time != null && F > 1 && T1 > T0) {
    const x = (D.capture_time - T0) / (T1 - T0);
    // the thumb travels across (width - thumb), approximate with a small inset
    const gm = $("grasp-mark"), gl = $("grasp-lbl");
    gm.hidden = gl.hidden = false;
    gm.style.left = "calc(8px + (100% - 16px) * " + x.toFixed(5) + ")";
    gl.style.left = gm.style.left;
  }

  // ---------- math
  function quatMat(x, y, z, w, R) {
    const n = Math.hypot(x, y, z, w) || 1; x /= n; y /= n; z /= n; w /= n;
    R[0] = 1 - 2 * (y * y + z * z); R[1] = 2 * (x * y - z * w); R[2] = 2 * (x * z + y * w);
    R[3] = 2 * (x * y + z * w); R[4] = 1 - 2 * (x * x + z * z); R[5] = 2 * (y * z - x * w);
    R[6] = 2 * (x * z - y * w); R[7] = 2 * (y * z + x * w); R[8] = 1 - 2 * (x * x + y * y);
    return R;
  }
  const BR = new Float64Array(9 * B), BP = new Float64Array(3 * B);
  function setFrame(k) {
    for (let b = 0; b < B; b++) {
      const q = (k * B + b) * 4, p = (k * B + b) * 3;
      const R = BR.subarray(9 * b, 9 * b + 9);
      quatMat(QUAT[q], QUAT[q + 1], QUAT[q + 2], QUAT[q + 3], R);
      BP[3 * b] = POS[p]; BP[3 * b + 1] = POS[p + 1]; BP[3 * b + 2] = POS[p + 2];
    }
  }
  function toWorld(b, x, y, z, out, o) {
    const R = 9 * b;
    out[o] = BR[R] * x + BR[R + 1] * y + BR[R + 2] * z + BP[3 * b];
    out[o + 1] = BR[R + 3] * x + BR[R + 4] * y + BR[R + 5] * z + BP[3 * b + 1];
    out[o + 2] = BR[R + 6] * x + BR[R + 7] * y + BR[R + 8] * z + BP[3 * b + 2];
  }
  function sitePose(name) {  // world [R (9, row-major), p (3)] of a site, or null
    const s = site[name]; if (!s || s.body >= B) return null;
    const b = s.body, p = new Float64Array(3); toWorld(b, s.p[0], s.p[1], s.p[2], p, 0);
    const R = new Float64Array(9), A = BR.subarray(9 * b, 9 * b + 9);
    for (let i = 0; i < 3; i++) for (let j = 0; j < 3; j++)
      R[3 * i + j] = A[3 * i] * s.R[0][j] + A[3 * i + 1] * s.R[1][j] + A[3 * i + 2] * s.R[2][j];
    return [R, p];
  }

  // ---------- camera
  const cam0 = D.camera || { elev: 22, azim: -60, target: [0, 0, 0], radius: 3 };
  const cam = {};
  function resetCam() { cam.elev = cam0.elev; cam.azim = cam0.azim; cam.target = cam0.target.slice();
    cam.pan = [0, 0, 0]; cam.dist = cam0.radius / Math.tan(0.5 * FOV) * 0.68; cam.zoom = 1; }
  const FOV = 30 * Math.PI / 180;
  resetCam();
  const V = { eye: [0, 0, 0], r: [0, 0, 0], u: [0, 0, 0], f: [0, 0, 0], c: [0, 0, 0], persp: true, scale: 1, cx: 0, cy: 0 };
  function setupView(k) {
    const e = cam.elev * Math.PI / 180, a = cam.azim * Math.PI / 180;
    const d = [Math.cos(e) * Math.cos(a), Math.cos(e) * Math.sin(a), Math.sin(e)];
    const r = [-Math.sin(a), Math.cos(a), 0];
    const u = [d[1] * r[2] - d[2] * r[1], d[2] * r[0] - d[0] * r[2], d[0] * r[1] - d[1] * r[0]];
    let c = cam.target.slice();
    const fol = $("follow").value;
    if (F && fol !== "scene") {
      let p = null;
      if (fol === "ee") { const s = sitePose("ee"); if (s) p = s[1]; }
      else { const b = D.bodies.indexOf(fol); if (b >= 0) p = [BP[3 * b], BP[3 * b + 1], BP[3 * b + 2]]; }
      if (p) c = [p[0], p[1], p[2]];
    }
    for (let i = 0; i < 3; i++) c[i] += cam.pan[i];
    const dist = cam.dist / cam.zoom;
    V.c = c; V.r = r; V.u = u; V.f = [-d[0], -d[1], -d[2]];
    V.eye = [c[0] + dist * d[0], c[1] + dist * d[1], c[2] + dist * d[2]];
    V.persp = $("persp").checked;
    const W = cv.width, H = cv.height;
    V.cx = W / 2; V.cy = H / 2;
    const half = Math.min(W, H) / 2;
    V.focal = half / Math.tan(0.5 * FOV);            // perspective: pixels at unit depth
    V.scale = half / (dist * Math.tan(0.5 * FOV));   // orthographic: pixels per metre (same framing)
    V.dist = dist;
  }
  // project world point -> [sx, sy, depth]; depth < 0: behind the camera
  function proj(x, y, z, out, o) {
    const dx = x - V.eye[0], dy = y - V.eye[1], dz = z - V.eye[2];
    const vx = dx * V.r[0] + dy * V.r[1] + dz * V.r[2];
    const vy = dx * V.u[0] + dy * V.u[1] + dz * V.u[2];
    const vz = dx * V.f[0] + dy * V.f[1] + dz * V.f[2];
    if (V.persp) { const s = V.focal / Math.max(vz, 1e-3); out[o] = V.cx + vx * s; out[o + 1] = V.cy - vy * s; }
    else { out[o] = V.cx + vx * V.scale; out[o + 1] = V.cy - vy * V.scale; }
    out[o + 2] = vz;
  }

  // ---------- rendering
  const WV = new Float64Array(3 * NV), SV = new Float64Array(3 * NV);
  const depth = new Float64Array(NF), shade = new Float64Array(NF), order = new Uint32Array(NF), vis = new Uint8Array(NF);
  const trail = [];
  function colorStr(rgb, s, a) {
    return "rgba(" + Math.min(255, Math.round(rgb[0] * s * 255)) + "," + Math.min(255, Math.round(rgb[1] * s * 255)) + "," +
      Math.min(255, Math.round(rgb[2] * s * 255)) + "," + a + ")";
  }
  function drawArrow(p0, v, color, width, label, head) {
    const a = new Float64Array(3), b = new Float64Array(3);
    proj(p0[0], p0[1], p0[2], a, 0); proj(p0[0] + v[0], p0[1] + v[1], p0[2] + v[2], b, 0);
    if (a[2] <= 0 || b[2] <= 0) return;
    ctx.strokeStyle = color; ctx.fillStyle = color; ctx.lineWidth = width; ctx.lineCap = "round";
    ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
    const dx = b[0] - a[0], dy = b[1] - a[1], L = Math.hypot(dx, dy);
    if (head && L > 2) {
      const h = Math.min(14 * DPR, 0.45 * L + 4 * DPR), ux = dx / L, uy = dy / L;
      ctx.beginPath(); ctx.moveTo(b[0] + ux * 2, b[1] + uy * 2);
      ctx.lineTo(b[0] - ux * h - uy * h * 0.45, b[1] - uy * h + ux * h * 0.45);
      ctx.lineTo(b[0] - ux * h + uy * h * 0.45, b[1] - uy * h - ux * h * 0.45); ctx.closePath(); ctx.fill();
    }
    if (label) {
      ctx.font = "600 " + (13 * DPR) + "px system-ui, sans-serif";
      // at the tip, but at least 45 px right of and 30 px above the base (clear of the gripper
      // and of the E_d label), with a leader line when moved
      let tx = Math.max(b[0] + 8 * DPR, a[0] + 45 * DPR), ty = Math.min(b[1] - 6 * DPR, a[1] - 30 * DPR);
      if (tx !== b[0] + 8 * DPR || ty !== b[1] - 6 * DPR) {
        ctx.lineWidth = 1 * DPR; ctx.strokeStyle = color; ctx.beginPath();
        ctx.moveTo(b[0], b[1]); ctx.lineTo(tx - 3 * DPR, ty + 3 * DPR); ctx.stroke();
      }
      ctx.lineWidth = 3.5 * DPR; ctx.strokeStyle = "rgba(255,255,255,.9)";
      ctx.strokeText(label, tx, ty); ctx.fillStyle = color; ctx.fillText(label, tx, ty);
    }
  }
  function drawTriad(R, p, len, width, label, alpha) {
    const cols = ["rgba(214,39,40," + alpha + ")", "rgba(35,160,35," + alpha + ")", "rgba(31,95,214," + alpha + ")"];
    for (let j = 0; j < 3; j++) drawArrow(p, [R[j] * len, R[3 + j] * len, R[6 + j] * len], cols[j], width, null, false);
    if (label) {
      const a = new Float64Array(3); proj(p[0], p[1], p[2], a, 0);
      if (a[2] > 0) { ctx.font = "600 " + (12 * DPR) + "px system-ui, sans-serif"; ctx.lineWidth = 3 * DPR;
        const lx = a[0] - 44 * DPR, ly = a[1] + 26 * DPR;
        ctx.strokeStyle = "rgba(255,255,255,.9)"; ctx.strokeText(label, lx, ly);
        ctx.fillStyle = "#1b2230"; ctx.fillText(label, lx, ly); }
    }
  }
  function gizmo() {  // world axes in the lower-left corner
    const o = [46 * DPR, cv.height - 46 * DPR], L = 30 * DPR, names = ["x", "y", "z"];
    const cols = ["#d62728", "#23a023", "#1f5fd6"];
    const axes = [[1, 0, 0], [0, 1, 0], [0, 0, 1]].map((e, j) => ({ j: j,
      x: e[0] * V.r[0] + e[1] * V.r[1] + e[2] * V.r[2], y: e[0] * V.u[0] + e[1] * V.u[1] + e[2] * V.u[2],
      z: e[0] * V.f[0] + e[1] * V.f[1] + e[2] * V.f[2] }));
    axes.sort((p, q) => q.z - p.z);
    ctx.font = "600 " + (11 * DPR) + "px system-ui, sans-serif";
    for (const a of axes) {
      ctx.strokeStyle = cols[a.j]; ctx.fillStyle = cols[a.j]; ctx.lineWidth = 2.5 * DPR;
      ctx.beginPath(); ctx.moveTo(o[0], o[1]); ctx.lineTo(o[0] + a.x * L, o[1] - a.y * L); ctx.stroke();
      ctx.fillText(names[a.j], o[0] + a.x * (L + 8 * DPR) - 3 * DPR, o[1] - a.y * (L + 8 * DPR) + 4 * DPR);
    }
    ctx.fillStyle = "#5d6777"; ctx.font = (10 * DPR) + "px system-ui, sans-serif"; ctx.fillText("world", o[0] - 14 * DPR, o[1] + 36 * DPR);
  }
  let DPR = 1;
  function resize() {
    DPR = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(cv.clientWidth * DPR)), h = Math.max(1, Math.round(cv.clientHeight * DPR));
    if (cv.width !== w || cv.height !== h) { cv.width = w; cv.height = h; }
  }
  let frame = 0;
  function render() {
    const t0 = performance.now();
    resize();
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    const g = ctx.createLinearGradient(0, 0, 0, cv.height);
    g.addColorStop(0, "#f3f5f9"); g.addColorStop(1, "#cdd4de");
    ctx.fillStyle = g; ctx.fillRect(0, 0, cv.width, cv.height);
    if (!F) { ctx.fillStyle = "#333"; ctx.font = (16 * DPR) + "px sans-serif"; ctx.fillText("no frames", 20, 40); return; }
    setFrame(frame);
    setupView(frame);
    for (let v = 0; v < NV; v++) {
      toWorld(VB[v], VL[3 * v], VL[3 * v + 1], VL[3 * v + 2], WV, 3 * v);
      proj(WV[3 * v], WV[3 * v + 1], WV[3 * v + 2], SV, 3 * v);
    }
    // light from the upper left of the viewer
    const L = [0, 0, 0];
    for (let i = 0; i < 3; i++) L[i] = -V.f[i] + 0.6 * V.u[i] - 0.4 * V.r[i];
    const ln = Math.hypot(L[0], L[1], L[2]); L[0] /= ln; L[1] /= ln; L[2] /= ln;
    let nvis = 0;
    for (let f = 0; f < NF; f++) {
      const s = FS[f], e = FS[f + 1];
      const a = 3 * FI[s], b = 3 * FI[s + 1], c = 3 * FI[s + 2];
      const ux = WV[b] - WV[a], uy = WV[b + 1] - WV[a + 1], uz = WV[b + 2] - WV[a + 2];
      const vx = WV[c] - WV[a], vy = WV[c + 1] - WV[a + 1], vz = WV[c + 2] - WV[a + 2];
      let nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
      const nn = Math.hypot(nx, ny, nz); if (nn < 1e-14) continue;
      nx /= nn; ny /= nn; nz /= nn;
      let toEye;
      if (V.persp) toEye = nx * (V.eye[0] - WV[a]) + ny * (V.eye[1] - WV[a + 1]) + nz * (V.eye[2] - WV[a + 2]);
      else toEye = -(nx * V.f[0] + ny * V.f[1] + nz * V.f[2]);
      const col = COL[FC[f]], opaque = col[3] >= 0.999;
      if (opaque && toEye <= 0) continue;
      let z = 0, behind = false;
      for (let i = s; i < e; i++) { const d = SV[3 * FI[i] + 2]; if (d <= 0.01) behind = true; z += d; }
      if (behind) continue;
      depth[f] = z / (e - s);
      shade[f] = toEye > 0 ? 0.38 + 0.62 * Math.max(0, nx * L[0] + ny * L[1] + nz * L[2]) : 0.3;
      order[nvis++] = f;
    }
    const ord = Array.prototype.slice.call(order.subarray(0, nvis));
    ord.sort((p, q) => depth[q] - depth[p]);
    ctx.lineJoin = "round";
    for (const f of ord) {
      const s = FS[f], e = FS[f + 1], col = COL[FC[f]];
      ctx.beginPath();
      let i0 = 3 * FI[s]; ctx.moveTo(SV[i0], SV[i0 + 1]);
      for (let i = s + 1; i < e; i++) { const j = 3 * FI[i]; ctx.lineTo(SV[j], SV[j + 1]); }
      ctx.closePath();
      const st = colorStr(col, shade[f], col[3]);
      ctx.fillStyle = st; ctx.fill();
      if (col[3] >= 0.999) { ctx.strokeStyle = st; ctx.lineWidth = 0.8 * DPR; ctx.stroke(); }
    }
    // outlines of the translucent boxes (servicer base)
    const pa = new Float64Array(3), pb = new Float64Array(3), wa = new Float64Array(3), wb = new Float64Array(3);
    for (let k = 0; k < NE; k++) {
      toWorld(EB[k], EL[6 * k], EL[6 * k + 1], EL[6 * k + 2], wa, 0);
      toWorld(EB[k], EL[6 * k + 3], EL[6 * k + 4], EL[6 * k + 5], wb, 0);
      proj(wa[0], wa[1], wa[2], pa, 0); proj(wb[0], wb[1], wb[2], pb, 0);
      if (pa[2] <= 0 || pb[2] <= 0) continue;
      const col = COL[M.edge_color[k]];
      ctx.strokeStyle = colorStr(col, 0.75, 0.95); ctx.lineWidth = 1.2 * DPR;
      ctx.beginPath(); ctx.moveTo(pa[0], pa[1]); ctx.lineTo(pb[0], pb[1]); ctx.stroke();
    }
    // world frame W at the origin
    drawTriad([1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 0, 0], 0.3, 2 * DPR, "W", 0.9);
    const ee = sitePose("ee");
    // path of the end effector up to now
    if ($("showTrail").checked && ee) {
      ctx.strokeStyle = "rgba(20,110,190,.6)"; ctx.lineWidth = 1.5 * DPR; ctx.setLineDash([5 * DPR, 4 * DPR]); ctx.beginPath();
      const k0 = Math.max(0, frame - 4000), sp = new Float64Array(3); let started = false;
      const s = site.ee, bb = s.body;
      for (let k = k0; k <= frame; k += 1) {
        const q = (k * B + bb) * 4, p = (k * B + bb) * 3, R = quatMat(QUAT[q], QUAT[q + 1], QUAT[q + 2], QUAT[q + 3], new Float64Array(9));
        const x = R[0] * s.p[0] + R[1] * s.p[1] + R[2] * s.p[2] + POS[p];
        const y = R[3] * s.p[0] + R[4] * s.p[1] + R[5] * s.p[2] + POS[p + 1];
        const z = R[6] * s.p[0] + R[7] * s.p[1] + R[8] * s.p[2] + POS[p + 2];
        proj(x, y, z, sp, 0); if (sp[2] <= 0) { started = false; continue; }
        if (!started) { ctx.moveTo(sp[0], sp[1]); started = true; } else ctx.lineTo(sp[0], sp[1]);
      }
      ctx.stroke(); ctx.setLineDash([]);
    }
    if ($("showG").checked) { const gp = sitePose("grasp"); if (gp) drawTriad(gp[0], gp[1], 0.6 * D.triad_length, 1.5 * DPR, "G", 0.8); }
    if ($("showDes").checked && isFinite(PD[3 * frame]) && isFinite(QD[4 * frame])) {
      const R = quatMat(QD[4 * frame], QD[4 * frame + 1], QD[4 * frame + 2], QD[4 * frame + 3], new Float64Array(9));
      drawTriad(R, [PD[3 * frame], PD[3 * frame + 1], PD[3 * frame + 2]], D.triad_length, 3 * DPR, "E_d", 1.0);
    }
    // on/off thrusters open in this frame: a plume leaving the site along -z (the force's opposite)
    if ($("showPlumes").checked) for (let j = 0; j < THR.length; j++) {
      if (!FIRE[frame * THR.length + j]) continue;
      const sp = sitePose(THR[j]); if (!sp) continue;
      const R = sp[0], L = 0.4;
      drawArrow(sp[1], [-R[2] * L, -R[5] * L, -R[8] * L], "rgba(255,90,20,.85)", 7 * DPR, "", false);
      drawArrow(sp[1], [-R[2] * 0.6 * L, -R[5] * 0.6 * L, -R[8] * 0.6 * L], "rgba(255,220,80,.95)", 3 * DPR, "", false);
    }
    const post = PHASE[frame] > 0;
    const fx = FW[3 * frame], fy = FW[3 * frame + 1], fz = FW[3 * frame + 2];
    const tx = TW[3 * frame], ty = TW[3 * frame + 1], tz = TW[3 * frame + 2];
    const fm = Math.hypot(fx, fy, fz), tm = Math.hypot(tx, ty, tz);
    if (post && ee && $("showTorque").checked)
      drawArrow(ee[1], [tx * D.torque_scale, ty * D.torque_scale, tz * D.torque_scale], "#8a3ffc", 3 * DPR,
        "\u03c4 = " + tm.toFixed(2) + " N m", true);
    if (post && ee && $("showForce").checked)
      drawArrow(ee[1], [fx * D.force_scale, fy * D.force_scale, fz * D.force_scale], "#ff8c00", 4 * DPR,
        "F = " + fm.toFixed(2) + " N", true);
    gizmo();
    // HUD
    const t = T[frame];
    $("tbig").textContent = "t = " + t.toFixed(2) + " s";
    $("tlabel").textContent = t.toFixed(2) + " / " + T1.toFixed(2) + " s  (" + (frame + 1) + "/" + F + ")";
    const ph = $("phase");
    ph.className = post ? "post" : "approach";
    ph.textContent = post ? "post-grasp stabilization" : (D.outcome === "no capture" && D.capture_time == null ? "approach (no capture)" : "approach");
    let ftxt = "";
    if (post) {
      ftxt = "|F_c| = " + fm.toFixed(2) + " N   |\u03c4_c| = " + tm.toFixed(2) + " N m";
      if (D.capture_time != null) ftxt += "\nsince grasp: " + (t - D.capture_time).toFixed(2) + " s";
    } else if (D.capture_time != null) ftxt = "grasp in " + (D.capture_time - t).toFixed(2) + " s";
    $("force").textContent = ftxt;
    slider.value = frame;
    document.body.dataset.ready = "1";
    document.body.dataset.frame = String(frame);
    document.body.dataset.renderMs = (performance.now() - t0).toFixed(1);
  }
  let pending = false;
  function redraw() { if (!pending) { pending = true; requestAnimationFrame(() => { pending = false; render(); }); } }

  // ---------- playback
  let playing = false, simT = T0, last = 0;
  function findFrame(t) { let lo = 0, hi = F - 1; while (lo < hi) { const m = (lo + hi + 1) >> 1; if (T[m] <= t + 1e-6) lo = m; else hi = m - 1; } return lo; }
  function setPlaying(p) {
    playing = p && F > 1; playBtn.innerHTML = playing ? "&#10074;&#10074; pause" : "&#9654; play";
    if (playing) { if (frame >= F - 1) { frame = 0; } simT = T[frame]; last = performance.now(); requestAnimationFrame(tick); }
  }
  function tick(now) {
    if (!playing) return;
    const dt = Math.min(0.25, (now - last) / 1000); last = now;
    simT += dt * parseFloat($("speed").value);
    if (simT >= T1) { if ($("loop").checked) simT = T0; else { simT = T1; frame = F - 1; render(); setPlaying(false); return; } }
    frame = findFrame(simT); render();
    requestAnimationFrame(tick);
  }
  playBtn.addEventListener("click", () => setPlaying(!playing));
  slider.addEventListener("input", () => { frame = parseInt(slider.value, 10) || 0; simT = T[frame]; redraw(); });
  ["follow", "persp", "showDes", "showG", "showForce", "showTorque", "showTrail", "showPlumes"].forEach(id => $(id).addEventListener("change", redraw));
  $("reset").addEventListener("click", () => { resetCam(); $("follow").value = "scene"; redraw(); });
  function closeup() { $("follow").value = "ee"; cam.pan = [0, 0, 0]; cam.zoom = Math.max(1, cam0.radius / 0.8); redraw(); }
  $("closeup").addEventListener("click", closeup);
  window.addEventListener("resize", redraw);
  document.addEventListener("keydown", ev => {
    if (ev.target && ev.target.tagName === "SELECT") return;
    if (ev.key === " ") { ev.preventDefault(); setPlaying(!playing); }
    else if (ev.key === "ArrowRight") { frame = Math.min(F - 1, frame + (ev.shiftKey ? 20 : 1)); simT = T[frame]; redraw(); ev.preventDefault(); }
    else if (ev.key === "ArrowLeft") { frame = Math.max(0, frame - (ev.shiftKey ? 20 : 1)); simT = T[frame]; redraw(); ev.preventDefault(); }
    else if (ev.key === "Home") { frame = 0; simT = T0; redraw(); }
    else if (ev.key === "End") { frame = Math.max(0, F - 1); simT = T1; redraw(); }
  });
  // ---------- mouse / touch
  let drag = null;
  cv.addEventListener("contextmenu", ev => ev.preventDefault());
  cv.addEventListener("pointerdown", ev => { drag = { x: ev.clientX, y: ev.clientY, pan: ev.shiftKey || ev.button === 2 || ev.button === 1 };
    cv.setPointerCapture(ev.pointerId); cv.classList.add("drag"); });
  cv.addEventListener("pointermove", ev => {
    if (!drag) return;
    const dx = ev.clientX - drag.x, dy = ev.clientY - drag.y; drag.x = ev.clientX; drag.y = ev.clientY;
    if (drag.pan) {
      const mpp = 2 * (V.dist * Math.tan(0.5 * FOV)) / (Math.min(cv.clientWidth, cv.clientHeight) || 1);
      for (let i = 0; i < 3; i++) cam.pan[i] += (-dx * V.r[i] + dy * V.u[i]) * mpp;
    } else { cam.azim -= dx * 0.4; cam.elev = Math.max(-89, Math.min(89, cam.elev + dy * 0.4)); }
    redraw();
  });
  const endDrag = () => { drag = null; cv.classList.remove("drag"); };
  cv.addEventListener("pointerup", endDrag); cv.addEventListener("pointercancel", endDrag);
  cv.addEventListener("wheel", ev => { ev.preventDefault(); cam.zoom = Math.max(0.2, Math.min(40, cam.zoom * Math.exp(-ev.deltaY * 0.0015))); redraw(); }, { passive: false });

  // deep links: replay.html#t=20.5 opens at that time, #t=20&play plays from there
  function fromHash() {
    const h = (location.hash || "").replace(/^#/, ""), m = /(?:^|&)t=([-+0-9.eE]+)/.exec(h);
    if (m && F) { frame = findFrame(parseFloat(m[1])); simT = T[frame]; }
    if (/(?:^|&)closeup(?:&|$)/.test(h)) closeup();
    if (/(?:^|&)play(?:&|$)/.test(h)) setPlaying(true);
    redraw();
  }
  window.addEventListener("hashchange", fromHash);
  frame = 0;
  fromHash();
  render();
})();
"""
