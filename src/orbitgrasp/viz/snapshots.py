"""Still images of a run at the start, the grasp instant and the end (the paper's Fig. 5 top row).

:func:`write_snapshots` renders ``snapshot_start.png``, ``snapshot_grasp.png`` and
``snapshot_end.png`` from a run folder's ``scene.xml`` (visual geometry) and
``snapshots.json`` (world poses of every body at the instants "start", "grasp", "end").

Rendering is matplotlib 3-D (Agg canvas, no display, no OpenGL): every visual geom becomes
polygons (:mod:`orbitgrasp.viz.scene3d`), all in ONE ``Poly3DCollection`` so that
matplotlib depth-sorts them together; back faces of opaque geoms are culled for the
orthographic camera and faces are flat-shaded by a light attached to the camera. MuJoCo's own
offscreen renderer is not used: it needs an OpenGL context, which headless machines (CI, this
project's containers) usually lack, and the stills must be reproducible everywhere.

The three stills share one camera (:func:`orbitgrasp.viz.scene3d.default_camera` of the
grasp instant, else of the start: the replay's default view too; orthographic, equal axis
scales) and one set of axis limits, which contains every body
at the three instants, so the motion between them can be compared by eye. Each still has an
inset: a close-up of the end effector (gripper) with the client's grasp handle, drawn with the
same camera, with the end-effector frame E and the grasp frame G as RGB (= x y z) triads; the
main axes are the inertial frame W. At
the grasp instant (the poses are recorded just before the grasp weld closes) the inset shows
the gripper on the handle: E on G.

A run without a grasp ("no capture", or a run shorter than the approach) has no "grasp"
instant: ``snapshot_grasp.png`` is then a placeholder that says "no capture".
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

from .scene3d import (SceneMesh, default_camera, load_scene_mesh, poses_from_snapshot, site_pose, world_edges,
                      world_vertices)

INSTANTS = ("start", "grasp", "end")
TITLES = {"start": "start of the approach", "grasp": "grasp instant", "end": "end of the post-grasp stabilization"}

INSET_HALF_WIDTH_M = 0.32
TRIAD_LENGTH_M = 0.15
DPI = 110
FIGSIZE = (9.0, 6.0)
MAIN_RECT = (0.0, 0.0, 0.68, 0.93)
INSET_RECT = (0.675, 0.42, 0.315, 0.47)


def view_vectors(elev_deg: float, azim_deg: float):
    """Unit vectors (to viewer, screen right, screen up) of a camera at elevation/azimuth
    (matplotlib's ``view_init`` convention, world z up)."""
    e, a = math.radians(elev_deg), math.radians(azim_deg)
    eye = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    right = np.array([-math.sin(a), math.cos(a), 0.0])
    up = np.cross(eye, right)
    return eye, right, up


def shaded_faces(mesh: SceneMesh, poses: dict, eye: np.ndarray, light: np.ndarray):
    """World polygons, face RGBA and edge RGBA for body ``poses``, back faces of opaque geoms
    culled for an orthographic camera looking along ``-eye``."""
    V = world_vertices(mesh, poses)
    polys, fc, ec = [], [], []
    for f, ci in zip(mesh.faces, mesh.face_color):
        p = V[f]
        q = np.roll(p, -1, axis=0)
        n = np.array([np.sum((p[:, 1] - q[:, 1]) * (p[:, 2] + q[:, 2])),
                      np.sum((p[:, 2] - q[:, 2]) * (p[:, 0] + q[:, 0])),
                      np.sum((p[:, 0] - q[:, 0]) * (p[:, 1] + q[:, 1]))])
        nn = np.linalg.norm(n)
        if nn < 1e-15:
            continue
        n /= nn
        rgba = mesh.colors[ci]
        front = float(n @ eye) > 0
        if rgba[3] >= 0.999 and not front:
            continue
        s = 0.38 + 0.62 * max(0.0, float(n @ light)) if front else 0.3
        c = np.clip(rgba[:3] * s, 0, 1)
        polys.append(p)
        fc.append([*c, rgba[3]])
        # opaque: edges of the face's colour hide the seams; translucent: no edges (outlines instead)
        ec.append([*c, 1.0] if rgba[3] >= 0.999 else [0, 0, 0, 0])
    return polys, np.array(fc).reshape(-1, 4), np.array(ec).reshape(-1, 4)


def _outlines(mesh: SceneMesh, poses: dict):
    """Edges of the translucent boxes (the servicer base), drawn over the faces."""
    sel = np.array([mesh.colors[mesh.face_color[mesh.face_geom == g][0], 3] < 0.999 if np.any(mesh.face_geom == g)
                    else False for g in mesh.edge_geom], dtype=bool)
    if not np.any(sel):
        return None
    E = world_edges(mesh, poses)[sel]
    cols = []
    for g in mesh.edge_geom[sel]:
        rgba = mesh.colors[mesh.face_color[mesh.face_geom == g][0]]
        cols.append([*(rgba[:3] * 0.5), 0.9])
    lc = Line3DCollection(list(E), colors=cols, linewidths=0.9)
    lc.set_zorder(2)
    return lc


def _draw_mesh(ax, mesh: SceneMesh, poses: dict, polys, facecolors, edgecolors, linewidth: float) -> None:
    """The shaded faces and the body outlines on one 3-D axes (an artist belongs to one axes,
    so the main view and the inset each get their own)."""
    coll = Poly3DCollection(polys, facecolors=facecolors, edgecolors=edgecolors, linewidths=linewidth, zsort="average")
    coll.set_zorder(1)
    ax.add_collection3d(coll)
    outline = _outlines(mesh, poses)
    if outline is not None:
        ax.add_collection3d(outline)


def _triads(ax, frames, length, zorder):
    segs, cols = [], []
    for R, p in frames:
        for k, c in enumerate(((0.9, 0.1, 0.1, 1), (0.1, 0.75, 0.1, 1), (0.1, 0.3, 0.95, 1))):
            segs.append([p, p + length * R[:, k]])
            cols.append(c)
    lc = Line3DCollection(segs, colors=cols, linewidths=2.0)
    lc.set_zorder(zorder)
    ax.add_collection3d(lc)


def _setup_axes(ax, centre, half, elev, azim):
    ax.set_proj_type("ortho")
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.computed_zorder = False


def render_snapshot(mesh: SceneMesh, poses: dict, out: Path, title: str, centre: np.ndarray, half: float,
                    camera: dict, inset: bool = True) -> Path:
    """Render one still of the scene at body ``poses`` into the PNG ``out``."""
    elev, azim = camera["elev"], camera["azim"]
    eye, right, up = view_vectors(elev, azim)
    light = eye + 0.6 * up - 0.4 * right
    light /= np.linalg.norm(light)
    polys, fc, ec = shaded_faces(mesh, poses, eye, light)
    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_axes(MAIN_RECT, projection="3d")
    _setup_axes(ax, centre, half, elev, azim)
    _draw_mesh(ax, mesh, poses, polys, fc, ec, 0.7)
    frames = []
    if "ee" in mesh.sites:
        frames.append(site_pose(mesh, poses, "ee"))
    if "grasp" in mesh.sites:
        frames.append(site_pose(mesh, poses, "grasp"))
    # the axes are the world (inertial) frame W
    ax.set_xlabel("x (m)", fontsize=8, labelpad=-8)
    ax.set_ylabel("y (m)", fontsize=8, labelpad=-8)
    ax.set_zlabel("z (m)", fontsize=8, labelpad=-8)
    ax.tick_params(labelsize=6, pad=-3)
    fig.suptitle(title, fontsize=11, y=0.975)
    if inset and frames:
        R_e, p_e = frames[0]
        ax2 = fig.add_axes(INSET_RECT, projection="3d")
        _setup_axes(ax2, p_e, INSET_HALF_WIDTH_M, elev, azim)
        ax2.set_axis_off()
        _draw_mesh(ax2, mesh, poses, polys, fc, ec, 0.3)
        _triads(ax2, frames, TRIAD_LENGTH_M, 3)
        ax2.patch.set_alpha(0.0)
        x0, y0, w, h = INSET_RECT
        fig.text(x0 + w / 2, y0 - 0.012, f"close-up of the end effector ({2 * INSET_HALF_WIDTH_M:.2g} m wide)\n"
                 "E (end effector), G (grasp): RGB = x y z", fontsize=7.5, ha="center", va="top")
        fig.add_artist(_inset_box(fig, INSET_RECT))
    with np.errstate(over="ignore"):  # matplotlib pads ragged polygons with huge values
        fig.savefig(out, dpi=DPI, facecolor="white",
                    metadata={"Title": title, "Description": f"orbitgrasp snapshot; camera elev {elev} deg, azim {azim} deg"})
    return Path(out)


def _inset_box(fig, rect):
    from matplotlib.patches import Rectangle

    return Rectangle(rect[:2], rect[2], rect[3], transform=fig.transFigure, fill=False, lw=0.8, ec="0.5")


def render_placeholder(out: Path, title: str, text: str) -> Path:
    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    FigureCanvasAgg(fig)
    fig.suptitle(title, fontsize=11, y=0.975)
    fig.text(0.5, 0.5, text, ha="center", va="center", fontsize=22, color="0.35")
    fig.savefig(out, dpi=DPI, facecolor="white",
                metadata={"Title": title, "Description": f"orbitgrasp snapshot placeholder: {text}"})
    return Path(out)


def _times(run_dir: Path) -> dict:
    """Time of each instant, from bodies.parquet / metrics.json when available."""
    t = {"start": 0.0}
    mpath = run_dir / "metrics.json"
    m = json.loads(mpath.read_text()) if mpath.is_file() else {}
    if m.get("capture_time_s") is not None:
        t["grasp"] = float(m["capture_time_s"])
    bpath = run_dir / "bodies.parquet"
    if bpath.is_file():
        import pyarrow.parquet as pq

        tt = pq.read_table(bpath, columns=["t"]).column("t").to_numpy()
        if len(tt):
            t["end"] = float(tt[-1])
    elif m.get("sim_time_s") is not None:
        t["end"] = float(m["sim_time_s"])
    return t


def _scenario_label(run_dir: Path) -> str:
    """``"SIM: "`` from scenario.json (empty if unknown)."""
    try:
        name = json.loads((run_dir / "scenario.json").read_text())["spec"]["name"]
    except (OSError, ValueError, KeyError, TypeError):
        return ""
    return f"{str(name).upper()}: "


def scene_bounds(mesh: SceneMesh, pose_sets: list[dict], margin: float = 0.15):
    """Centre and half width of a cube containing the meshes at every pose set."""
    pts = np.vstack([world_vertices(mesh, p) for p in pose_sets])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return (lo + hi) / 2, float(np.max(hi - lo)) / 2 + margin


def write_snapshots(run_dir: str | Path) -> list[Path]:
    """Write ``snapshot_start.png``, ``snapshot_grasp.png``, ``snapshot_end.png`` in ``run_dir``.

    Needs ``scene.xml`` and ``snapshots.json``. Without a "grasp" instant, the grasp still is a
    placeholder saying "no capture". Returns the paths written.

    Raises:
        FileNotFoundError: if ``scene.xml`` or ``snapshots.json`` is missing.
    """
    run_dir = Path(run_dir)
    for f in ("scene.xml", "snapshots.json"):
        if not (run_dir / f).is_file():
            raise FileNotFoundError(f"{run_dir / f}: missing (a run folder written by 'orbitgrasp run')")
    mesh = load_scene_mesh(run_dir)
    snaps = json.loads((run_dir / "snapshots.json").read_text())
    poses = {k: poses_from_snapshot(v) for k, v in snaps.items() if k in INSTANTS and v}
    times = _times(run_dir)
    label = _scenario_label(run_dir)
    centre, half = scene_bounds(mesh, list(poses.values()))
    camera = default_camera(mesh, poses.get("grasp") or poses.get("start") or next(iter(poses.values()), {}))
    out = []
    for k in INSTANTS:
        path = run_dir / f"snapshot_{k}.png"
        tt = times.get(k)
        title = f"{label}{TITLES[k]}" + (f",  t = {tt:.2f} s" if tt is not None else "")
        if k in poses:
            render_snapshot(mesh, poses[k], path, title, centre, half, camera)
        else:
            render_placeholder(path, label + TITLES[k], "no capture" if k == "grasp" else f"no '{k}' poses")
        out.append(path)
    return out
