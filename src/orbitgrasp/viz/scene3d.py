"""Polygon meshes of a run's visual geometry, shared by the 3-D replay and the snapshot stills.

A run folder's ``scene.xml`` (the MuJoCo MJCF of the plant) is compiled with MuJoCo and its
visual geoms (``group == 1``; every geom if none is in group 1) are turned into convex polygon
meshes *in their body's frame*: boxes (6 quads), capsules, cylinders, spheres and ellipsoids
(surfaces of revolution, quads and pole triangles). Every face is wound counter-clockwise seen
from outside (its Newell normal points away from the geom centre; all geoms are convex), so a
renderer can cull back faces of opaque geoms.

Colours are the geom's material colour (MuJoCo keeps ``geom_rgba`` at its default when a
material is set) or ``geom_rgba``. The servicer base box is drawn translucent
(:data:`TRANSLUCENT`) because the reaction wheels sit inside it.

World poses come from ``bodies.parquet`` (quaternions ``x, y, z, w``) or ``snapshots.json``
(rotation matrices); :func:`world_faces` places the meshes at given body poses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..spatial import quat_wxyz_to_xyzw, rotation_from_quat_xyzw

# geom name -> alpha used instead of the material's (the wheels are inside the base box)
TRANSLUCENT = {"base": 0.35}

_BOX, _SPHERE, _CAPSULE, _ELLIPSOID, _CYLINDER = 6, 2, 3, 4, 5


@dataclass
class SceneMesh:
    """Visual geometry of a scene, in body frames.

    Attributes:
        bodies: body names (MuJoCo bodies 1.., the world body excluded), the order of
            ``vertex_body`` indices.
        vertices: ``(V, 3)`` vertex positions in their body's frame (m).
        vertex_body: ``(V,)`` index into ``bodies`` of each vertex.
        faces: list of vertex-index arrays (one per face, 3 or more vertices, CCW from outside).
        face_color: ``(Fc,)`` index into ``colors`` of each face.
        colors: ``(C, 4)`` RGBA in [0, 1].
        face_geom: ``(Fc,)`` geom index of each face (for tests and filtering).
        geom_names: MuJoCo geom names ("" if unnamed), by geom index.
        sites: site name -> ``(body index, position in body (3,), rotation in body (3, 3))``.
        edges: ``(E, 2, 3)`` outline segments (the 12 edges of every box) in body frames.
        edge_body: ``(E,)`` body index of each segment; edge_geom: its geom index.
    """

    bodies: list[str]
    vertices: np.ndarray
    vertex_body: np.ndarray
    faces: list[np.ndarray]
    face_color: np.ndarray
    colors: np.ndarray
    face_geom: np.ndarray
    geom_names: list[str] = field(default_factory=list)
    sites: dict[str, tuple[int, np.ndarray, np.ndarray]] = field(default_factory=dict)
    edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    edge_body: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    edge_geom: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def translucent(self, face_or_color_index: np.ndarray | int, by: str = "face") -> np.ndarray:
        """Whether faces (``by="face"``) or colours (``by="color"``) are translucent."""
        ci = self.face_color[face_or_color_index] if by == "face" else face_or_color_index
        return self.colors[ci, 3] < 0.999


def _revolve(profile: list[tuple[float, float]], segments: int) -> tuple[np.ndarray, list[list[int]]]:
    """Surface of revolution about z of a profile ``[(z, radius), ...]`` (radius 0 = pole)."""
    verts: list[np.ndarray] = []
    ring_index: list[list[int]] = []
    ang = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    for z, r in profile:
        if r <= 1e-12:
            ring_index.append([len(verts)] * segments)
            verts.append(np.array([0.0, 0.0, z]))
        else:
            start = len(verts)
            verts.extend(np.column_stack([r * np.cos(ang), r * np.sin(ang), np.full(segments, z)]))
            ring_index.append(list(range(start, start + segments)))
    faces: list[list[int]] = []
    for a, b in zip(ring_index[:-1], ring_index[1:]):
        for k in range(segments):
            k1 = (k + 1) % segments
            f = [a[k], a[k1], b[k1], b[k]]
            dedup = [v for i, v in enumerate(f) if v != f[i - 1]]
            if len(dedup) >= 3:
                faces.append(dedup)
    return np.array(verts), faces


def _box(h: np.ndarray, max_edge: float):
    """Box of half extents ``h``, each face split into a grid of cells no longer than
    ``max_edge`` (small faces keep painter's-algorithm depth sorting right next to big ones)."""
    verts: list[np.ndarray] = []
    faces: list[list[int]] = []
    for axis in range(3):
        for sgn in (-1.0, 1.0):
            u, v = [(axis + 1) % 3, (axis + 2) % 3][:: int(sgn)]  # u x v = sgn * e_axis (outward)
            nu = max(1, int(np.ceil(2 * h[u] / max_edge)))
            nv = max(1, int(np.ceil(2 * h[v] / max_edge)))
            start = len(verts)
            for i in range(nu + 1):
                for j in range(nv + 1):
                    p = np.zeros(3)
                    p[axis] = sgn * h[axis]
                    p[u] = -h[u] + 2 * h[u] * i / nu
                    p[v] = -h[v] + 2 * h[v] * j / nv
                    verts.append(p)
            idx = lambda i, j: start + i * (nv + 1) + j  # noqa: E731
            for i in range(nu):
                for j in range(nv):
                    faces.append([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)])
    return np.array(verts), faces


def _bands(z0: float, z1: float, r: float, max_edge: float) -> list[tuple[float, float]]:
    n = max(1, int(np.ceil(abs(z1 - z0) / max_edge)))
    return [(z0 + (z1 - z0) * k / n, r) for k in range(n + 1)]


def primitive_mesh(geom_type: int, size: np.ndarray, segments: int = 16, rings: int = 3, max_edge: float = 0.15):
    """Vertices ``(V, 3)`` and faces (lists of vertex indices) of a MuJoCo primitive in the
    geom's own frame, or ``None`` for unsupported types (planes, meshes, ...). Flat faces and
    straight bands are split so that no edge is longer than about ``max_edge`` (m)."""
    size = np.asarray(size, dtype=float)
    if geom_type == _BOX:
        return _box(size[:3], max_edge)
    if geom_type == _CAPSULE:
        r, hl = size[0], size[1]
        a = [0.5 * np.pi * k / rings for k in range(rings + 1)]
        prof = [(-hl - r * np.cos(x), r * np.sin(x)) for x in a]
        prof += _bands(-hl, hl, r, max_edge)[1:-1]
        prof += [(hl + r * np.cos(x), r * np.sin(x)) for x in reversed(a)]
        return _revolve(prof, segments)
    if geom_type == _CYLINDER:
        r, hl = size[0], size[1]
        verts, faces = _revolve(_bands(-hl, hl, r, max_edge), segments)
        nring = len(verts) // segments
        faces.append(list(range(segments - 1, -1, -1)))
        faces.append(list(range((nring - 1) * segments, nring * segments)))
        return verts, faces
    if geom_type in (_SPHERE, _ELLIPSOID):
        n = 2 * rings + 2
        a = [np.pi * k / n for k in range(n + 1)]
        verts, faces = _revolve([(-np.cos(x), np.sin(x)) for x in a], segments)
        scale = np.full(3, size[0]) if geom_type == _SPHERE else size[:3]
        return verts * scale, faces
    return None


def _newell(p: np.ndarray) -> np.ndarray:
    q = np.roll(p, -1, axis=0)
    return np.array([np.sum((p[:, 1] - q[:, 1]) * (p[:, 2] + q[:, 2])),
                     np.sum((p[:, 2] - q[:, 2]) * (p[:, 0] + q[:, 0])),
                     np.sum((p[:, 0] - q[:, 0]) * (p[:, 1] + q[:, 1]))])


def scene_mesh(xml: str, segments: int = 16, rings: int = 3, max_edge: float = 0.15) -> SceneMesh:
    """Compile the MJCF text ``xml`` and mesh its visual geoms (see module docstring)."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(xml)
    bodies = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}" for b in range(1, m.nbody)]
    visual = [g for g in range(m.ngeom) if m.geom_group[g] == 1] or list(range(m.ngeom))
    geom_names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(m.ngeom)]
    verts_all, vbody, faces_all, fcol, fgeom, colors = [], [], [], [], [], []
    color_index: dict[tuple, int] = {}
    edges, ebody, egeom = [], [], []
    nv = 0
    for g in visual:
        b = int(m.geom_bodyid[g])
        if b == 0:
            continue  # static world geoms: none in our scenes
        mesh = primitive_mesh(int(m.geom_type[g]), m.geom_size[g], segments, rings, max_edge)
        if mesh is None:
            continue
        v, faces = mesh
        R = rotation_from_quat_xyzw(quat_wxyz_to_xyzw(np.asarray(m.geom_quat[g])))
        if int(m.geom_type[g]) == _BOX:
            h = np.asarray(m.geom_size[g][:3], dtype=float)
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
            for i in range(8):
                for bit in (4, 2, 1):
                    if not i & bit:
                        edges.append(np.stack([corners[i], corners[i | bit]]) @ R.T + m.geom_pos[g])
                        ebody.append(b - 1)
                        egeom.append(g)
        v = v @ R.T + m.geom_pos[g]
        centre = np.asarray(m.geom_pos[g], dtype=float)
        rgba = np.array(m.mat_rgba[m.geom_matid[g]] if m.geom_matid[g] >= 0 else m.geom_rgba[g], dtype=float)
        if geom_names[g] in TRANSLUCENT:
            rgba[3] = TRANSLUCENT[geom_names[g]]
        key = tuple(np.round(rgba, 4))
        ci = color_index.setdefault(key, len(colors))
        if ci == len(colors):
            colors.append(rgba)
        for f in faces:
            f = list(f)
            p = v[f]
            if np.dot(_newell(p), p.mean(axis=0) - centre) < 0:
                f = f[::-1]
            faces_all.append(np.array(f, dtype=np.int64) + nv)
            fcol.append(ci)
            fgeom.append(g)
        verts_all.append(v)
        vbody.extend([b - 1] * len(v))
        nv += len(v)
    sites = {}
    for s in range(m.nsite):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s) or f"site{s}"
        Rs = rotation_from_quat_xyzw(quat_wxyz_to_xyzw(np.asarray(m.site_quat[s])))
        sites[name] = (int(m.site_bodyid[s]) - 1, np.array(m.site_pos[s], dtype=float), Rs)
    return SceneMesh(
        bodies=bodies,
        vertices=np.vstack(verts_all) if verts_all else np.zeros((0, 3)),
        vertex_body=np.array(vbody, dtype=np.int64),
        faces=faces_all,
        face_color=np.array(fcol, dtype=np.int64),
        colors=np.array(colors, dtype=float).reshape(-1, 4),
        face_geom=np.array(fgeom, dtype=np.int64),
        geom_names=geom_names,
        sites=sites,
        edges=np.array(edges, dtype=float).reshape(-1, 2, 3),
        edge_body=np.array(ebody, dtype=np.int64),
        edge_geom=np.array(egeom, dtype=np.int64),
    )


def load_scene_mesh(run_dir: str | Path, **kw) -> SceneMesh:
    """:func:`scene_mesh` of ``run_dir/scene.xml``."""
    return scene_mesh((Path(run_dir) / "scene.xml").read_text(), **kw)


def world_vertices(mesh: SceneMesh, poses: dict[str, tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Vertices in world coordinates for body poses ``{body: (R (3, 3), p (3,))}``.

    Bodies missing from ``poses`` stay at the identity (their vertices are then NaN-free but
    meaningless; callers pass every body)."""
    out = mesh.vertices.copy()
    for i, name in enumerate(mesh.bodies):
        if name not in poses:
            continue
        R, p = poses[name]
        sel = mesh.vertex_body == i
        out[sel] = mesh.vertices[sel] @ np.asarray(R, dtype=float).T + np.asarray(p, dtype=float)
    return out


def world_edges(mesh: SceneMesh, poses: dict[str, tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Outline segments ``(E, 2, 3)`` in world coordinates for body poses ``poses``."""
    out = mesh.edges.copy()
    for i, name in enumerate(mesh.bodies):
        sel = mesh.edge_body == i
        if name in poses and np.any(sel):
            R, p = poses[name]
            out[sel] = mesh.edges[sel] @ np.asarray(R, dtype=float).T + np.asarray(p, dtype=float)
    return out


def default_camera(mesh: SceneMesh, poses: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict:
    """A view (``{"elev": deg, "azim": deg}``, world z up) showing servicer, arm and client side
    by side and the grasp handle in profile, for body poses ``poses`` (best: the grasp instant).

    The view direction is normal to the plane spanned by the handle axis (grasp point to client
    CoM, the grasp site's z) and the line from the client to the base, tilted towards the
    servicer horizontally (the arm is in front), on the side with positive elevation; the elevation is kept
    in [10, 45] deg.
    """
    try:
        Rg, pg = site_pose(mesh, poses, "grasp")
        pc = np.asarray(poses["client"][1], dtype=float)
        pb = np.asarray(poses["base"][1], dtype=float)
    except KeyError:
        return {"elev": 22.0, "azim": -60.0}
    h = Rg[:, 2]
    d = pb - pc
    nd = np.linalg.norm(d)
    n = np.cross(h, d)
    if nd < 1e-9 or np.linalg.norm(n) < 1e-9 * max(nd, 1.0):
        n = np.cross(np.array([0.0, 0.0, 1.0]), d if nd > 1e-9 else np.array([1.0, 0.0, 0.0]))
    n /= max(np.linalg.norm(n), 1e-12)
    if n[2] < 0:
        n = -n
    dh = np.array([d[0], d[1], 0.0])
    eye = n + 0.6 * dh / max(np.linalg.norm(dh), 1e-12) if np.linalg.norm(dh) > 1e-9 else n
    eye /= np.linalg.norm(eye)
    elev = float(np.clip(np.degrees(np.arcsin(np.clip(eye[2], -1, 1))), 10.0, 45.0))
    azim = float(np.degrees(np.arctan2(eye[1], eye[0])))
    return {"elev": round(elev, 1), "azim": round(azim, 1)}


def site_pose(mesh: SceneMesh, poses: dict[str, tuple[np.ndarray, np.ndarray]], site: str):
    """World pose ``(R, p)`` of a site for body poses ``poses``."""
    b, ps, Rs = mesh.sites[site]
    R, p = poses[mesh.bodies[b]]
    R = np.asarray(R, dtype=float)
    return R @ Rs, R @ ps + np.asarray(p, dtype=float)


def poses_from_snapshot(snap: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``snapshots.json`` instant (``{body: [R 3x3 list, p 3-list]}``) as numpy poses."""
    return {k: (np.asarray(v[0], dtype=float).reshape(3, 3), np.asarray(v[1], dtype=float)) for k, v in snap.items()}
