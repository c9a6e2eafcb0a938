"""The data dictionary of a run's logs: unit, frame and meaning of every column.

One table, :data:`LOG_ENTRIES` (``log.parquet``, written by ``mission._record`` and the compiled
loop's peaks) and :data:`BODY_ENTRIES` (``bodies.parquet``, ``mission._record_poses``), is the
single source of

* the per-column metadata of the Parquet files (field metadata ``unit``, ``frame``,
  ``meaning``; :func:`orbitgrasp.analysis.logio.write_log`), readable by any Parquet reader;
* ``docs/log.md`` (``python tools/gen_docs.py``).

A log entry of shape ``(T, k)`` is stored as ``k`` columns ``name[0] .. name[k-1]``
(:mod:`orbitgrasp.analysis.logio`); :func:`describe` answers for such a column with its
component's unit and label. ``tests/test_docs.py`` checks that every column a real run writes
has an entry here (a new log column without one fails the test).

Frames (docs/conventions.md): W world; B base (origin at its box centre, principal axes);
E end effector (tool tip, z the approach axis); C client CoM frame. Twists are ``[v; w]``,
wrenches ``[f; tau]``, quaternions ``(x, y, z, w)`` mapping the frame's vectors to W.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

_XYZ = ("x", "y", "z")
_QUAT = ("x", "y", "z", "w")
_TWIST = ("v_x", "v_y", "v_z", "w_x", "w_y", "w_z")
_WRENCH = ("f_x", "f_y", "f_z", "tau_x", "tau_y", "tau_z")


@dataclass(frozen=True)
class Entry:
    """One log entry (a scalar column, or the columns ``name[i]`` of a vector).

    ``unit``: one unit for every component, or a tuple with one per component; ``components``:
    labels of the components (``None``: the index names a joint or wheel, ``name[i]`` is joint
    or wheel ``i + 1``); ``frame``: axes and reference point ("-" for scalars without one).
    """

    name: str
    unit: str | tuple[str, ...]
    frame: str
    meaning: str
    components: tuple[str, ...] | None = None
    when: str = ""  # written only by runs with this scenario table (e.g. "[sensors.flight]"); "": by every run

    def unit_of(self, i: int | None) -> str:
        if isinstance(self.unit, tuple):
            return self.unit[i] if i is not None and i < len(self.unit) else ", ".join(dict.fromkeys(self.unit))
        return self.unit

    def component(self, i: int | None) -> str:
        if i is None:
            return ""
        if self.components is None:
            return f"{i + 1}"
        return self.components[i] if i < len(self.components) else str(i)


_LIN_ANG = ("m/s",) * 3 + ("rad/s",) * 3
_FLIGHT = "[sensors.flight]"
_F_T = ("N",) * 3 + ("N m",) * 3

LOG_ENTRIES: tuple[Entry, ...] = (
    Entry("t", "s", "-", "simulated time of the row (a row every simulation.log_every control steps)"),
    Entry("post_grasp", "0/1", "-", "1 after the grasp (the controller's post-grasp phase), 0 during the approach"),
    Entry("base_position", "m", "W", "origin of the base frame B in the world", _XYZ),
    Entry("base_quaternion", "-", "B to W", "attitude of the base, unit quaternion (x, y, z, w)", _QUAT),
    Entry("base_twist", _LIN_ANG, "B axes, at B's origin", "base velocity [v; w] (Pinocchio free flyer, LOCAL)", _TWIST),
    Entry("q", "rad", "joint", "arm joint angles, joint i + 1 in column [i]"),
    Entry("dq", "rad/s", "joint", "arm joint rates"),
    Entry("q_des", "rad", "joint", "T2's desired joint angles (approach: the reference; post-grasp: the safe posture)"),
    Entry("dq_des", "rad/s", "joint", "T2's desired joint rates"),
    Entry("wheel_speed", "rad/s", "wheel axis", "reaction-wheel rates relative to the base, wheel j + 1 in column [j]"),
    Entry("ee_position", "m", "W", "end-effector frame E's origin (tool tip), as the controller's model computes it", _XYZ),
    Entry("ee_quaternion", "-", "E to W", "end-effector attitude, unit quaternion (x, y, z, w)", _QUAT),
    Entry("ee_position_des", "m", "W", "T1's desired end-effector position (approach trajectory)", _XYZ),
    Entry("ee_quaternion_des", "-", "E_des to W", "T1's desired end-effector attitude (x, y, z, w)", _QUAT),
    Entry("ee_twist_des", _LIN_ANG, "W axes, at E's origin", "T1's desired end-effector twist [v; w]", _TWIST),
    Entry("ee_position_error_m", "m", "-", "|p_des - p| of the end effector (Euclidean norm)"),
    Entry("ee_orientation_error_rad", "rad", "-", "rotation angle between desired and actual end-effector attitude"),
    Entry("client_position", "m", "W", "client CoM (origin of C)", _XYZ),
    Entry("client_quaternion", "-", "C to W", "client attitude (x, y, z, w)", _QUAT),
    Entry("client_twist", _LIN_ANG, "C axes, at the client CoM", "client velocity [v; w]", _TWIST),
    # [sensors.flight] only (sensing/feed.py); NaN after the grasp (the client is no longer tracked)
    Entry("client_estimate_position", "m", "W", "the client filter's CoM estimate at the row's time (latency-compensated prediction)", _XYZ, when=_FLIGHT),
    Entry("client_estimate_quaternion", "-", "C^ to W", "the client filter's attitude estimate (x, y, z, w)", _QUAT, when=_FLIGHT),
    Entry("client_estimate_twist", _LIN_ANG, "C^ axes, at the client CoM", "the client filter's twist estimate [v; w]", _TWIST, when=_FLIGHT),
    Entry("client_estimate_error", ("m",) * 3 + ("rad",) * 3 + ("m/s",) * 3 + ("rad/s",) * 3, "W (p, v); C^ axes (theta, w)",
          "truth minus estimate [dp; dtheta; dv; dw] (R_true = R^ exp(dtheta)), the filter's error state",
          ("p_x", "p_y", "p_z", "th_x", "th_y", "th_z", "v_x", "v_y", "v_z", "w_x", "w_y", "w_z"), when=_FLIGHT),
    Entry("client_estimate_3sigma", ("m",) * 3 + ("rad",) * 3 + ("m/s",) * 3 + ("rad/s",) * 3, "as client_estimate_error",
          "3 sqrt(P_ii) of the filter's covariance, predicted to the row's time (every sensors.flight.covariance_log_every rows, NaN between)",
          ("p_x", "p_y", "p_z", "th_x", "th_y", "th_z", "v_x", "v_y", "v_z", "w_x", "w_y", "w_z"), when=_FLIGHT),
    Entry("client_estimate_position_error_m", "m", "-", "|dp| of client_estimate_error", when=_FLIGHT),
    Entry("client_estimate_attitude_error_deg", "deg", "-", "|dtheta| of client_estimate_error", when=_FLIGHT),
    Entry("base_estimate_attitude_error", "rad", "B^ axes", "base attitude truth minus the attitude filter's estimate (R_true = R^ exp(dtheta))", _XYZ, when=_FLIGHT),
    Entry("base_estimate_attitude_3sigma", "rad", "B^ axes", "3 sqrt(P_ii) of the attitude filter (rows as client_estimate_3sigma)", _XYZ, when=_FLIGHT),
    Entry("base_estimate_gyro_bias", "rad/s", "B axes", "the attitude filter's gyro bias estimate", _XYZ, when=_FLIGHT),
    Entry("F_c", _F_T, "E axes, about E's origin",
          "interaction wrench [f; tau] the client exerts on the end effector, the plant's ground truth; 0 before the grasp", _WRENCH),
    Entry("F_c_estimate", _F_T, "E axes, about E's origin", "the controller's eq. (5) estimate of F_c", _WRENCH),
    Entry("F_e_nominal", _F_T, "W axes, about E's origin", "T1's nominal end-effector wrench F'_e (eq. 15, before the force QP)", _WRENCH),
    Entry("F_e", _F_T, "W axes, about E's origin", "T1's wrench after the force QP F_e* (eqs. 19-22; = F'_e when the QP is off or inactive)", _WRENCH),
    Entry("cmd_base_force", "N", "B axes, at B's origin", "thruster force the controller commanded", _XYZ),
    Entry("cmd_base_torque", "N m", "B axes", "thruster torque the controller commanded", _XYZ),
    Entry("base_force", "N", "B axes, at B's origin", "thruster force the plant applied (after saturation and faults; on/off thrusters: the open valves' force)", _XYZ),
    Entry("base_torque", "N m", "B axes", "thruster torque the plant applied (after saturation and faults; on/off thrusters: the open valves' torque)", _XYZ),
    Entry("joint_torque", "N m", "joint", "arm motor torques the plant applied"),
    Entry("wheel_torque", "N m", "wheel axis", "wheel motor torques the plant applied (on the rotor; the reaction acts on the base)"),
    Entry("force_qp_ok", "0/1", "-", "1 if the force QP (eqs. 19-22) was solved at this step (or is off)"),
    Entry("force_qp_active", "0/1", "-", "1 if a force-QP constraint was binding (F'_e was changed)"),
    Entry("torque_qp_ok", "0/1", "-", "1 if the torque QP (eqs. 23-25) was solved at this step (or is off)"),
    Entry("torque_qp_active", "0/1", "-", "1 if a torque-QP constraint was binding"),
    Entry("fault", "0/1", "-", "1 if the controller rejected the measurement and returned the safe command (info.fault)"),
    Entry("saturated", "0/1", "-", "1 if the plant clipped a command to an actuator limit"),
    Entry("momentum_linear", "N s", "W", "total linear momentum of servicer and client", _XYZ),
    Entry("momentum_angular", "N m s", "W axes, about the system CoM",
          "total angular momentum of servicer (wheels included) and client", _XYZ),
    Entry("momentum_wheels", "N m s", "W", "angular momentum stored in the wheels (their spin relative to the base)", _XYZ),
    Entry("momentum_client_linear", "N s", "W", "the client's linear momentum", _XYZ),
    Entry("momentum_client_angular", "N m s", "W axes, about the client CoM", "the client's angular momentum", _XYZ),
    Entry("base_client_distance_m", "m", "-", "minimum distance between the base box and the client box (negative: overlap)"),
    Entry("manipulability", "-", "-", "sqrt(det(J_m J_m^T)) of the arm Jacobian"),
    Entry("clearance_m", "m", "-", "smallest signed distance over every colliding body pair (servicer vs client, arm vs base; "
          "negative: overlap) after the last plant step"),
    Entry("impulse_base_force", "N s", "W", "thruster force impulse since the previous row (= change of total linear momentum)", _XYZ),
    Entry("impulse_base_torque", "N m s", "W", "thruster torque impulse since the previous row", _XYZ),
    Entry("impulse_angular_com", "N m s", "W axes, about the system CoM",
          "thruster torque plus the moment of the thruster force about the system CoM, integrated since the previous row "
          "(= change of momentum_angular)", _XYZ),
    Entry("thrust", "N", "along each thruster's direction, B axes",
          "on/off thrusters (model = 'pulsed'): the thrust of each thruster at this step, f_max while its valve is "
          "open, else 0 (the layout's order; base_force and base_torque are their wrench)"),
    Entry("impulse_joint", "N m s", "joint", "arm motor impulses since the previous row"),
    Entry("impulse_wheel", "N m s", "wheel axis", "wheel motor impulses since the previous row"),
    Entry("peak_ee_position_error_m", "m", "-", "max of ee_position_error_m over the control steps since the previous row (exact control-rate peak)"),
    Entry("peak_ee_orientation_error_rad", "rad", "-", "max of ee_orientation_error_rad over the control steps since the previous row"),
    Entry("peak_joint_error_rad", "rad", "-", "max over joints and control steps since the previous row of |q_des - q|"),
    Entry("peak_thruster_torque_Nm", "N m", "B axes", "max over axes and control steps since the previous row of the applied |tau_b,i|"),
    Entry("peak_force_ratio", "-", "E axes", "max over i = x, y, z and control steps since the previous row of |f_c,i| / F_c,max,i (0 before the grasp)"),
    Entry("peak_torque_ratio", "-", "E axes", "max over i = x, y, z and control steps since the previous row of |tau_c,i| / F_c,max,3+i (0 before the grasp)"),
)

BODY_ENTRIES: tuple[Entry, ...] = (
    Entry("t", "s", "-", "simulated time of the row"),
    Entry("<body>.p", "m", "W", "origin of MuJoCo body <body> (base, link1.., wheel1.., client, ...) in the world", _XYZ),
    Entry("<body>.q", "-", "body to W", "attitude of MuJoCo body <body>, unit quaternion (x, y, z, w)", _QUAT),
)

#: entries only some runs write: ``thrust`` (on/off thrusters, ``[servicer.thrusters] model = "pulsed"``)
OPTIONAL_LOG_ENTRIES = frozenset({"thrust"})

_BY_NAME = {e.name: e for e in LOG_ENTRIES}
_INDEXED = re.compile(r"^(?P<name>.*)\[(?P<index>\d+)\]$")


def entry(name: str, table: tuple[Entry, ...] = LOG_ENTRIES) -> Entry | None:
    """The entry of log entry ``name`` (``"F_c"``; bodies: ``"base.p"`` matches ``<body>.p``)."""
    if table is LOG_ENTRIES and name in _BY_NAME:
        return _BY_NAME[name]
    for e in table:
        if e.name == name:
            return e
        if e.name.startswith("<body>"):
            suffix = e.name[len("<body>"):]
            if name.endswith(suffix) and len(name) > len(suffix):
                return e
    return None


def describe(column: str, table: tuple[Entry, ...] = LOG_ENTRIES) -> dict[str, str] | None:
    """``{"unit", "frame", "meaning"}`` of a Parquet column (``"F_c[3]"``: the torque about x),
    or None if the dictionary has no entry for it."""
    m = _INDEXED.match(column)
    name, i = (m.group("name"), int(m.group("index"))) if m else (column, None)
    e = entry(name, table)
    if e is None:
        return None
    comp = e.component(i)
    meaning = e.meaning + (f" (component {comp})" if comp else "")
    return {"unit": e.unit_of(i), "frame": e.frame, "meaning": meaning}


def markdown() -> str:
    """docs/log.md: the tables of both files."""
    def rows(table):
        out = ["| column(s) | components | unit | frame | meaning |", "| --- | --- | --- | --- | --- |"]
        for e in table:
            if e.components is not None:
                label, comps = f"`{e.name}[0..{len(e.components) - 1}]`", ", ".join(e.components)
            elif e.frame == "joint":
                label, comps = f"`{e.name}[0..n-1]`", "joint 1 .. n"
            elif e.frame == "wheel axis":
                label, comps = f"`{e.name}[0..r-1]`", "wheel 1 .. r"
            else:
                label, comps = f"`{e.name}`", ""
            if isinstance(e.unit, tuple):
                units = list(dict.fromkeys(e.unit))
                unit = " ([0..2]), ".join(units) + " ([3..5])" if len(units) == 2 else ", ".join(units)
            else:
                unit = e.unit
            cells = [label, comps, unit, e.frame, e.meaning]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        return out

    lines = [
        "# The run logs: data dictionary",
        "",
        "<!-- generated by tools/gen_docs.py from src/orbitgrasp/analysis/logschema.py: do not edit -->",
        "",
        "A run folder holds two Parquet files (any Parquet reader opens them; every column is `float64`).",
        "A vector entry of width k is stored as k columns `name[0]` .. `name[k-1]`: `F_c[3]` is the torque",
        "about x of the interaction wrench, `q[0]` is joint 1. Each column's unit, frame and meaning",
        "are also in the file, as Parquet field metadata (`unit`, `frame`, `meaning`), e.g.",
        "`pyarrow.parquet.read_schema('log.parquet').field('F_c[3]').metadata`;",
        "the run's metadata (scenario, limits, capture time, variant) is JSON under the schema key",
        "`orbitgrasp`. Frames: W world, B base, E end effector (tool tip), C client CoM frame",
        "([conventions](conventions.md)); twists `[v; w]`, wrenches `[f; tau]`, quaternions `(x, y, z, w)`",
        "mapping the frame's vectors to W. Booleans are 0.0 / 1.0.",
        "",
        "## `log.parquet`: one row every `simulation.log_every` control steps",
        "",
        "The `peak_*` columns hold the maxima over every control step since the previous row, so",
        "the peaks of `metrics.json` are exact at the control rate while the log stays small.",
        "",
        *rows(LOG_ENTRIES),
        "",
        "## `bodies.parquet`: world poses of every MuJoCo body (for the replay)",
        "",
        *rows(BODY_ENTRIES),
        "",
    ]
    return "\n".join(lines)
