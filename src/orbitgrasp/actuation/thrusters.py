"""Thruster layouts as data: where each on/off thruster sits, where it pushes, and what it can do.

One thruster ``i`` (all in base axes B, SI units):

* ``r_i`` (m): its position, relative to **the base frame origin** (the geometric centre of the
  base box, which is also the CoM of the base body alone; docs/conventions.md, frame B). Not the
  system CoM, which moves with the arm: the base wrench of the controller's ``Gamma``
  (``Command.base_force, base_torque``) is "in B axes, about B's origin", and so is ``B`` here.
* ``d_i`` (unit): the direction of the force the thruster exerts **on the base** while open
  (its plume leaves along ``-d_i``). Given in the file as any non-zero vector; normalized here.
* ``f_max,i`` (N): its thrust while open; it is either off or at ``f_max,i`` (on/off valve).
* ``t_min,i`` (s): minimum on-time (a valve opened stays open at least this long; the minimum
  impulse bit is ``f_max,i t_min,i``).
* ``T`` (s): the valve (modulation) period, one for the whole layout: on-times are decided once
  per period (:mod:`orbitgrasp.actuation.modulation`). ``t_min,i <= T``.
* ``Isp_i`` (s): specific impulse; propellant mass flow while open is ``f_max,i / (Isp_i g0)``.

The wrench map (6 x N), force rows first (docs/conventions.md: wrenches are ``[f; tau]``)::

    B = [ d_1        ...  d_N       ]        base wrench  w = [f_b; tau_b] = B u,
        [ r_1 x d_1  ...  r_N x d_N ]        0 <= u_i <= f_max,i  (the thrust of thruster i)

A layout is usable when every base force and torque direction can be produced: the positive
span of B's columns is R^6 (:func:`check_layout`; the test is in
:mod:`orbitgrasp.actuation.attainable`). An unusable layout is refused with
:class:`~orbitgrasp.errors.ThrusterLayoutError` naming the direction it cannot produce.

Layouts come as ``[servicer.thrusters]`` data (:class:`LayoutSpec`): a named layout with
parameters (``"pods16"``, ``"pods12"``), or ``layout = "custom"`` with one
``[[servicer.thrusters.thruster]]`` table per thruster (:class:`ThrusterEntry`). The bundled
defaults for SIM and HIL are ``orbitgrasp/data/thrusters/{sim,hil}.toml`` (:func:`load_layout`),
each number an assumption of docs/assumptions.md ("On/off thrusters").
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from ..errors import ScenarioError, ThrusterLayoutError
from ..schema import NonNegative, Positive, Vec3
from ..schema import Strict as _Strict
from .attainable import axis_authority, signed_axes

G0 = 9.80665  # standard gravity (m/s^2), the definition of specific impulse in seconds

#: a layout axis counts as producible when its authority exceeds this fraction of its trivial
#: upper bound ``sum_j |B_ij| f_max,j`` (LP round-off is ~1e-9 of it; a usable layout has O(1)).
AUTHORITY_TOLERANCE = 1e-6


class ThrusterEntry(_Strict):
    """One thruster (a ``[[servicer.thrusters.thruster]]`` table), base axes, SI units."""

    name: str = ""
    position_m: Vec3 = Field(description="position relative to the base frame origin, base axes")
    direction: Vec3 = Field(description="direction of the force on the base (the plume leaves along -direction)")
    max_force_N: Positive
    min_on_time_s: Positive
    valve_period_s: Positive
    isp_s: Positive

    @field_validator("direction")
    @classmethod
    def _nonzero(cls, v):
        if np.linalg.norm(v) == 0:
            raise ValueError("a non-zero vector")
        return v

    @model_validator(mode="after")
    def _check(self):
        if self.min_on_time_s > self.valve_period_s:
            raise ValueError("min_on_time_s must not exceed valve_period_s")
        return self


class LayoutSpec(_Strict):
    """``[servicer.thrusters]``: a named layout with its parameters, or ``layout = "custom"``.

    Named layouts put four pods at the base's four vertical edges, ``standoff_m`` out from the
    box along x and y, at height ``pod_height_m`` (base z). ``pods16``: four thrusters per pod,
    ``+-z`` and an in-plane pair (``+-x`` on the pods at ``(+,+)`` and ``(-,-)``, ``+-y`` on the
    other two). ``pods12``: three per pod, ``+-z`` and one in-plane thruster (the minimal
    positively spanning in-plane set: ``-x`` at ``(+,+)``, ``+x`` at ``(-,-)``, ``-y`` at
    ``(+,-)``, ``+y`` at ``(-,+)``; their torques about z are ``+b, +b, -a, -a`` times the
    thrust, so a positive combination of the four cancels). All thrusters of a named layout share ``max_force_N``,
    ``min_on_time_s``, ``valve_period_s`` and ``isp_s``.
    """

    layout: Literal["pods16", "pods12", "custom"]
    max_force_N: Positive | None = None
    min_on_time_s: Positive | None = None
    valve_period_s: Positive | None = None
    isp_s: Positive | None = None
    standoff_m: NonNegative = 0.1
    pod_height_m: float = 0.0
    half_extents_m: Vec3 | None = Field(None, description="base box half-extents; default: the scenario's base")
    thruster: Annotated[list[ThrusterEntry], Field(max_length=256)] = []

    @model_validator(mode="after")
    def _check(self):
        if self.layout == "custom":
            if not self.thruster:
                raise ValueError("layout 'custom' needs [[servicer.thrusters.thruster]] entries")
        else:
            if self.thruster:
                raise ValueError(f"layout {self.layout!r} takes no [[thruster]] entries (use layout = 'custom')")
            missing = [k for k in ("max_force_N", "min_on_time_s", "valve_period_s", "isp_s") if getattr(self, k) is None]
            if missing:
                raise ValueError(f"layout {self.layout!r} needs {', '.join(missing)}")
            if self.min_on_time_s > self.valve_period_s:
                raise ValueError("min_on_time_s must not exceed valve_period_s")
        return self


@dataclass(frozen=True, eq=False)
class ThrusterLayout:
    """A validated thruster layout in SI units (arrays over the N thrusters, base axes)."""

    names: tuple[str, ...]
    positions: np.ndarray  # (N, 3) m, relative to the base frame origin
    directions: np.ndarray  # (N, 3) unit, force on the base
    max_force: np.ndarray  # (N,) N
    min_on_time: np.ndarray  # (N,) s
    valve_period: float  # s
    isp: np.ndarray  # (N,) s
    B: np.ndarray = field(init=False, repr=False)  # (6, N) wrench map

    def __post_init__(self):
        d = np.asarray(self.directions, float)
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        r = np.asarray(self.positions, float)
        object.__setattr__(self, "directions", d)
        object.__setattr__(self, "positions", r)
        for key in ("max_force", "min_on_time", "isp"):
            object.__setattr__(self, key, np.asarray(getattr(self, key), float))
        object.__setattr__(self, "B", np.vstack([d.T, np.cross(r, d).T]))

    @property
    def count(self) -> int:
        return len(self.names)

    @property
    def mass_flow(self) -> np.ndarray:
        """Propellant mass flow of each thruster while open, ``f_max / (Isp g0)`` (kg/s)."""
        return self.max_force / (self.isp * G0)

    @property
    def propellant_per_impulse(self) -> np.ndarray:
        """Propellant per newton-second of impulse, ``1 / (Isp g0)`` (kg / (N s))."""
        return 1.0 / (self.isp * G0)

    def wrench(self, forces: np.ndarray) -> np.ndarray:
        """The base wrench ``[f; tau]`` (N, N m; base axes, about the base origin) of thrusts ``u``."""
        return self.B @ np.asarray(forces, float)

    def authority(self) -> dict[str, float]:
        """Largest force (N) / torque (N m) along each signed base axis, others zero (LPs)."""
        return dict(zip([n for n, _ in signed_axes()], axis_authority(self.B, self.max_force)))


def check_layout(layout: ThrusterLayout, source: str = "<layout>", where: str = "servicer.thrusters") -> np.ndarray:
    """Refuse a layout that cannot produce force along or torque about some signed base axis.

    By the argument of :mod:`orbitgrasp.actuation.attainable`, the layout can produce every
    wrench direction exactly when all 12 signed axes have a positive authority; the first axis
    without one is named (``ThrusterLayoutError.axis``, ``.direction``). Also refuses layouts
    with more than one valve period or a minimum on-time above it. Returns the 12 authorities.
    """
    if layout.count == 0:
        raise ThrusterLayoutError(source, where, "at least one thruster")
    if np.any(layout.min_on_time > layout.valve_period * (1 + 1e-12)):
        i = int(np.argmax(layout.min_on_time - layout.valve_period))
        raise ThrusterLayoutError(source, where, f"thruster {layout.names[i]!r}: min_on_time_s must not exceed valve_period_s")
    try:
        auth = axis_authority(layout.B, layout.max_force)
    except RuntimeError as exc:  # every LP method failed: cannot vouch for the layout
        raise ThrusterLayoutError(source, where, f"a layout whose authority can be computed ({exc})") from None
    bound = np.abs(layout.B) @ layout.max_force  # trivial upper bound per wrench component
    bad = []
    for k, (name, e) in enumerate(signed_axes()):
        if not auth[k] > AUTHORITY_TOLERANCE * bound[k // 2]:
            bad.append((name, e))
    if bad:
        name, e = bad[0]
        kind = "force along" if name[1] == "f" else "torque about"
        sign, axis = name[0], name[-1]
        others = f" (nor {', '.join(n for n, _ in bad[1:])})" if len(bad) > 1 else ""
        raise ThrusterLayoutError(
            source, where,
            f"thrusters that can produce {kind} {sign}{axis} (base axes, wrench direction [f; tau] = "
            f"{np.array2string(e, precision=0, separator=', ')}); this layout cannot{others}",
            direction=e, axis=name,
        )
    return auth


def _pods(half_extents, standoff: float, height: float) -> list[tuple[str, np.ndarray, tuple[int, int]]]:
    a, b, _ = (float(v) for v in half_extents)
    out = []
    for k, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1)), start=1):
        out.append((f"P{k}", np.array([sx * (a + standoff), sy * (b + standoff), height]), (sx, sy)))
    return out


def _named_directions(layout: str, signs: tuple[int, int]) -> list[tuple[str, np.ndarray]]:
    ex, ey, ez = np.eye(3)
    dirs = [("+z", ez), ("-z", -ez)]
    diagonal = signs[0] * signs[1] > 0  # pods (+,+) and (-,-)
    if layout == "pods16":
        dirs += [("+x", ex), ("-x", -ex)] if diagonal else [("+y", ey), ("-y", -ey)]
    elif diagonal:  # pods12: one in-plane thruster per pod, all four torques about z cancelling
        dirs.append(("-x" if signs[0] > 0 else "+x", -signs[0] * ex))  # tau_z = +b each
    else:
        dirs.append(("+y" if signs[1] > 0 else "-y", signs[1] * ey))  # tau_z = -a each
    return dirs


def build_layout(spec: LayoutSpec, half_extents=None, source: str = "<layout>", where: str = "servicer.thrusters") -> ThrusterLayout:
    """A validated :class:`ThrusterLayout` from its spec. Named layouts need the base's
    half-extents (m): ``spec.half_extents_m``, else ``half_extents``."""
    if spec.layout == "custom":
        entries = spec.thruster
        periods = {e.valve_period_s for e in entries}
        if len(periods) > 1:
            raise ThrusterLayoutError(source, f"{where}.thruster", f"one valve_period_s for all thrusters (got {sorted(periods)})")
        names = tuple(e.name or f"T{i + 1}" for i, e in enumerate(entries))
        if len(set(names)) != len(names):
            raise ThrusterLayoutError(source, f"{where}.thruster", "distinct thruster names")
        layout = ThrusterLayout(
            names, np.array([e.position_m for e in entries]), np.array([e.direction for e in entries]),
            np.array([e.max_force_N for e in entries]), np.array([e.min_on_time_s for e in entries]),
            float(entries[0].valve_period_s), np.array([e.isp_s for e in entries]),
        )
    else:
        he = spec.half_extents_m if spec.half_extents_m is not None else half_extents
        if he is None:
            raise ThrusterLayoutError(source, f"{where}.half_extents_m", f"the base half-extents (m) for layout {spec.layout!r}")
        he = np.asarray(he, float)
        if he.shape != (3,) or np.any(he <= 0) or not np.all(np.isfinite(he)):
            raise ThrusterLayoutError(source, f"{where}.half_extents_m", "three positive numbers (m)")
        names, pos, dirs = [], [], []
        for pod, p, signs in _pods(he, spec.standoff_m, spec.pod_height_m):
            for dname, d in _named_directions(spec.layout, signs):
                names.append(f"{pod}{dname}")
                pos.append(p)
                dirs.append(d)
        n = len(names)
        layout = ThrusterLayout(
            tuple(names), np.array(pos), np.array(dirs), np.full(n, spec.max_force_N), np.full(n, spec.min_on_time_s),
            float(spec.valve_period_s), np.full(n, spec.isp_s),
        )
    check_layout(layout, source, where)
    return layout


def parse_layout(data: dict, half_extents=None, source: str = "<layout>", where: str = "servicer.thrusters") -> ThrusterLayout:
    """Validate a ``[servicer.thrusters]`` table given as a dict; errors name the field
    (:class:`~orbitgrasp.errors.ScenarioError`, or ``ThrusterLayoutError`` for an unusable one)."""
    try:
        spec = LayoutSpec.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in (where, *err.get("loc", ())))
        msg = {"extra_forbidden": "unknown key (a typo?)", "missing": "required field is missing"}.get(err.get("type"), err.get("msg", "invalid value"))
        msg = msg.removeprefix("Value error, ")
        raise ScenarioError(source, loc, msg) from None
    return build_layout(spec, half_extents, source, where)


def bundled_layout_path(name: str) -> Path | None:
    """Path of a layout shipped with the package (``sim``, ``hil``), or None."""
    p = resources.files("orbitgrasp") / "data" / "thrusters" / f"{name}.toml"
    return Path(str(p)) if p.is_file() else None


def _bundled_base_half_extents(name: str):
    p = resources.files("orbitgrasp") / "data" / "scenarios" / f"{name}.toml"
    if not p.is_file():
        return None
    with open(str(p), "rb") as fh:
        return tomllib.load(fh)["servicer"]["base"]["half_extents_m"]


def load_layout(path_or_name: str | Path, half_extents=None) -> ThrusterLayout:
    """A layout from a TOML file holding a ``[servicer.thrusters]`` table, or a bundled one by
    name (``"sim"``, ``"hil"``: the defaults, on the base of the bundled scenario of that name
    unless ``half_extents`` is given)."""
    p = Path(path_or_name)
    name = str(path_or_name)
    if not p.is_file():
        bundled = bundled_layout_path(name)
        if bundled is None:
            raise ScenarioError(name, "", "no such layout file, and no bundled layout of that name (try 'sim' or 'hil')")
        p = bundled
        if half_extents is None:
            half_extents = _bundled_base_half_extents(name)
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(p), "", f"not valid TOML: {exc}") from None
    table = data.get("servicer", {}).get("thrusters") if isinstance(data.get("servicer"), dict) else None
    if not isinstance(table, dict):
        raise ScenarioError(str(p), "servicer.thrusters", "a [servicer.thrusters] table")
    return parse_layout(table, half_extents, str(p))


__all__ = [
    "G0",
    "LayoutSpec",
    "ThrusterEntry",
    "ThrusterLayout",
    "build_layout",
    "check_layout",
    "load_layout",
    "parse_layout",
]
