"""Figures of a run (paper Figs. 5 and 6) and of a with/without-QP comparison.

Every function takes a run's time-series ``log`` (column name -> array of shape ``(T,)`` or
``(T, k)``, as recorded by :mod:`orbitgrasp.mission` or read by
:func:`orbitgrasp.analysis.logio.read_log`) and its ``meta`` dict, saves one PNG (130 dpi)
and returns its path. Figures are built on :class:`matplotlib.figure.Figure` with the Agg
canvas, so nothing here touches pyplot's global state or needs a display.

The approach and post-grasp phases are split on the ``post_grasp`` column (> 0.5 is
post-grasp). The grasp instant is ``meta["capture_time_s"]`` if present, else the first
post-grasp sample. Sizes (joints ``n``, wheels ``r``) are taken from the arrays.

Post-grasp time axes (time since grasp, s) are by default "symlog": linear over the first
second, where the contact spike lives (it lasts a fraction of a second), then logarithmic
over the settling (tens of seconds); pass ``post_time_scale="linear"`` for the paper's axis.

``meta`` keys used: ``scenario``, ``variant`` (optional), ``capture_time_s`` (optional),
``F_c_max`` (6-list: N, N, N, Nm, Nm, Nm), ``tau_b_max_Nm`` (3-list, Nm).

Conventions of the logged signals (see ``mission._record``): ``F_c`` is the ground-truth
wrench the client exerts on the end effector in end-effector axes, ``F_c_estimate`` the
controller's estimate; ``client_twist`` is in client body axes; quaternions are scalar-last
``(x, y, z, w)``; momenta are in world axes, angular about the system CoM, and "total" is the
whole simulated world (servicer and client, before and after the grasp).
"""

from __future__ import annotations

import functools
import math
import warnings
from pathlib import Path
from typing import Iterable

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator
from orbitgrasp.spatial import euler_xyz_deg_from_quats

from orbitgrasp.analysis.metrics import PAPER_TABLE_III

DPI = 130
SETTLING_SPEED_DEG = 0.1  # deg/s, Table III settling threshold on every joint speed

_RC = {
    "font.size": 11,
    "axes.titlesize": 11.5,
    "axes.labelsize": 11,
    "xtick.labelsize": 9.5,
    "ytick.labelsize": 9.5,
    "legend.fontsize": 8.5,
    "lines.linewidth": 1.3,
}
_XYZ = ("x", "y", "z")
_GRASP_STYLE = dict(color="tab:red", lw=1.2, ls="-", alpha=0.8, zorder=1)
_LIMIT_STYLE = dict(ls="--", lw=1.1, zorder=1)


# ------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------
def _styled(func):
    """Run a figure function (building, drawing and saving) under this module's rc style."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with mpl.rc_context(_RC):
            return func(*args, **kwargs)

    return wrapper


def _new_figure(figsize: tuple[float, float]) -> Figure:
    fig = Figure(figsize=figsize, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    fig.clear()
    return path


def _title(meta: dict, what: str) -> str:
    scen = str(meta.get("scenario", "?"))
    variant = str(meta.get("variant", "") or "")
    return f"{what}: {scen}" + (f" ({variant})" if variant else "")


def _phases(log: dict, meta: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, float | None]:
    """``t``, approach mask, post-grasp mask, grasp time (None without post-grasp samples)."""
    t = np.asarray(log["t"], dtype=float)
    post = np.asarray(log.get("post_grasp", np.zeros_like(t)), dtype=float) > 0.5
    t_g = None
    if np.any(post):
        cap = meta.get("capture_time_s")
        t_g = float(cap) if cap is not None and np.isfinite(cap) else float(t[post][0])
    return t, ~post, post, t_g


def _finish(ax: Axes, xlabel: str | None, ylabel: str, title: str | None = None,
            legend: bool = False, handles=None, ncol: int = 1, loc: str = "best") -> None:
    """Grid, axis labels, left-aligned title and (optionally) a legend."""
    ax.grid(True, which="major", alpha=0.35)
    if ax.get_yscale() == "log":
        ax.grid(True, which="minor", alpha=0.12)
    if xlabel:
        ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, loc="left")
    if legend:
        kw = dict(ncol=ncol, loc=loc, framealpha=0.85, handlelength=2.2, borderaxespad=0.3,
                  columnspacing=1.0, labelspacing=0.25)
        if handles is not None:
            ax.legend(handles=handles, **kw)
        else:
            ax.legend(**kw)


def _positive(y: np.ndarray, dynamic_range: float = 1e9) -> np.ndarray:
    """``y`` clipped for a log axis: zeros/negatives raised to a floor ``max(y) / range``
    (or the smallest positive value if that is larger), NaNs kept."""
    y = np.asarray(y, dtype=float)
    pos = y[np.isfinite(y) & (y > 0)]
    if pos.size == 0:
        return np.full_like(y, np.nan)
    floor = max(pos.min(), pos.max() / dynamic_range)
    return np.where(np.isfinite(y), np.maximum(y, floor), np.nan)


def _euler_deg(quat_xyzw: np.ndarray) -> np.ndarray:
    """Intrinsic XYZ Euler angles (deg) of scalar-last quaternions, unwrapped in time.
    Rows with a zero or non-finite quaternion give NaN."""
    q = np.asarray(quat_xyzw, dtype=float)
    out = np.full((q.shape[0], 3), np.nan)
    ok = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(q, axis=1) > 1e-12)
    if np.any(ok):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # gimbal-lock warning near theta = +-90 deg
            e = np.radians(euler_xyz_deg_from_quats(q[ok]))
        out[ok] = np.degrees(np.unwrap(e, axis=0))
    return out


def _align_branch(des: np.ndarray, act: np.ndarray) -> np.ndarray:
    """Shift each column of ``des`` by a multiple of 360 deg to start on ``act``'s branch."""
    des = des.copy()
    for j in range(des.shape[1]):
        both = np.flatnonzero(np.isfinite(des[:, j]) & np.isfinite(act[:, j]))
        if both.size:
            k = both[0]
            des[:, j] -= 360.0 * np.round((des[k, j] - act[k, j]) / 360.0)
    return des


def _headroom(ax: Axes, frac: float) -> None:
    """Raise the top y limit so the data stays in the lower ``1 - frac`` of the axes (room
    for a legend at the top); works on linear, log and symlog axes."""
    lo, hi = ax.get_ylim()
    tr = ax.yaxis.get_transform()
    a, b = tr.transform([lo, hi])
    if not (np.isfinite(a) and np.isfinite(b)) or b <= a:
        return
    ax.set_ylim(lo, float(tr.inverted().transform([a + (b - a) / (1.0 - frac)])[0]))


def _legend_frac(n_entries: int, ncol: int, height_in: float) -> float:
    """Approximate fraction of an axes' height taken by a top legend of ``n_entries``."""
    rows = math.ceil(max(n_entries, 1) / max(ncol, 1))
    return min(0.6, (0.05 + 0.17 * rows) / max(height_in, 0.5))


def _axes_height_in(ax: Axes) -> float:
    return ax.get_position().height * ax.figure.get_figheight()


def _top_legend(ax: Axes, ncol: int, handles=None, loc: str = "upper right", twin: Axes | None = None) -> None:
    """Legend at the top of ``ax`` (drawn on ``twin`` if given, so the twin's lines do not
    cover it), with head room made on ``ax`` (and ``twin``) so it covers no data."""
    if handles is None:
        handles = [h for h in ax.get_lines() if not (h.get_label() or "_").startswith("_")]
    frac = _legend_frac(len(handles), ncol, _axes_height_in(ax))
    for a in (ax, twin):
        if a is not None:
            _headroom(a, frac)
    host = twin if twin is not None else ax
    host.legend(handles=handles, ncol=ncol, loc=loc, framealpha=0.9, handlelength=2.2, borderaxespad=0.3,
                columnspacing=1.0, labelspacing=0.25)


def _post_time_axis(ax: Axes, scale: str, linthresh_s: float, x: np.ndarray) -> None:
    """Post-grasp time axis over ``x`` (time since grasp, s). ``"symlog"`` is linear over the
    first ``linthresh_s`` seconds (the contact transient) and logarithmic after (the
    settling), with plain-number ticks; ``"linear"`` is the paper's axis."""
    x = x[np.isfinite(x)]
    x_max = float(x.max()) if x.size else 1.0
    if scale == "linear":
        _xlim_from(ax, x, 0.0)
        return
    if scale != "symlog":
        raise ValueError(f"post-grasp time scale must be 'symlog' or 'linear', got {scale!r}")
    ax.set_xscale("symlog", linthresh=linthresh_s, linscale=1.5)
    ax.set_xlim(-0.03 * linthresh_s, x_max * 1.02)
    ticks = [f * linthresh_s for f in (0, 0.25, 0.5, 0.75)]
    decade = linthresh_s
    while decade <= x_max * 1.02:
        ticks += [m * decade for m in (1, 2, 5) if m * decade <= x_max * 1.02]
        decade *= 10
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_locator(NullLocator())


def _grasp_line(ax: Axes, x: float, label: bool = True) -> None:
    ax.axvline(x, label="grasp" if label else None, **_GRASP_STYLE)


def _no_capture(ax: Axes, ylabel: str, title: str) -> None:
    ax.text(0.5, 0.5, "no capture", transform=ax.transAxes, ha="center", va="center",
            fontsize=14, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_ylabel(ylabel)
    ax.set_title(title, loc="left")


def _limit_lines(ax: Axes, limits: Iterable[float], colors: Iterable[str], label: str) -> None:
    """Dashed lines at +-limit; one black pair if all limits are equal, else one per colour."""
    limits = [float(v) for v in limits]
    if not limits:
        return
    if np.allclose(limits, limits[0]):
        for s in (1, -1):
            ax.axhline(s * limits[0], color="k", label=f"{label} = ±{limits[0]:g}" if s > 0 else None,
                       **_LIMIT_STYLE)
    else:
        for v, c, comp in zip(limits, colors, _XYZ):
            for s in (1, -1):
                ax.axhline(s * v, color=c, label=f"{label} {comp} = ±{v:g}" if s > 0 else None,
                           **_LIMIT_STYLE)


def _ylim_with(ax: Axes, data: np.ndarray, limits: Iterable[float], pad: float = 0.12) -> None:
    """y limits covering the data and the +-limits."""
    vals = np.concatenate([np.ravel(data)[np.isfinite(np.ravel(data))], np.asarray(list(limits), float),
                           -np.asarray(list(limits), float)])
    if vals.size == 0:
        return
    lo, hi = float(vals.min()), float(vals.max())
    span = hi - lo if hi > lo else 1.0
    ax.set_ylim(lo - pad * span, hi + pad * span)


def _xlim_from(ax: Axes, x: np.ndarray, x0: float | None = None) -> None:
    """x limits spanning ``x`` (and ``x0``), with a small margin so lines at the ends show."""
    x = x[np.isfinite(x)]
    if x.size == 0:
        return
    lo, hi = float(x.min()), float(x.max())
    if x0 is not None:
        lo, hi = min(lo, x0), max(hi, x0)
    m = 0.015 * (hi - lo if hi > lo else 1.0)
    ax.set_xlim(lo - m, hi + m)


def _vec(log: dict, name: str, T: int, k: int | None = None) -> np.ndarray:
    """``log[name]`` as a float (T, k) array (NaN-filled (T, k or 0) if missing)."""
    if name not in log:
        return np.full((T, k or 0), np.nan)
    a = np.asarray(log[name], dtype=float)
    return a[:, None] if a.ndim == 1 else a


def _fmax(meta: dict) -> np.ndarray:
    return np.asarray(meta.get("F_c_max", [np.nan] * 6), dtype=float).reshape(6)


def _taumax(meta: dict) -> np.ndarray:
    return np.asarray(meta.get("tau_b_max_Nm", [np.nan] * 3), dtype=float).reshape(3)


# ------------------------------------------------------------------------------------------
# Fig. 5
# ------------------------------------------------------------------------------------------
def _period_mean(t: np.ndarray, y: np.ndarray, period: float) -> np.ndarray:
    """Each row replaced by the mean of the rows of its valve period ``[j T, (j + 1) T)``."""
    j = np.floor(np.asarray(t, float) / period + 1e-9).astype(np.int64)
    j -= j.min(initial=0)
    count = np.bincount(j).astype(float)
    out = np.empty_like(y, dtype=float)
    for i in range(y.shape[1]):
        out[:, i] = (np.bincount(j, weights=np.nan_to_num(y[:, i])) / np.maximum(count, 1))[j]
    return out


def _thrust_torque(log: dict, meta: dict, t: np.ndarray, T: int) -> tuple[np.ndarray, np.ndarray | None, str]:
    """The logged thruster torque and, for on/off thrusters (``meta["thrusters"] == "pulsed"``),
    its mean over each valve period (``meta["valve_period_s"]``), with the panel's title words."""
    tb = _vec(log, "base_torque", T, 3)
    period = meta.get("valve_period_s")
    if meta.get("thrusters") == "pulsed" and period:
        return tb, _period_mean(t, tb, float(period)), "on/off (thin; bold: valve-period mean)"
    return tb, None, ""


def _torque_panel(ax: Axes, x: np.ndarray, tau_b: np.ndarray, tau_r: np.ndarray, title: str,
                  tau_max: np.ndarray | None, tau_b_mean: np.ndarray | None = None) -> tuple[Axes, list]:
    """Thruster torque (3 comps, solid, left axis) and wheel torques (r comps, dashed, right
    axis; the two scales can differ by orders of magnitude). Returns the twin axis and the
    legend handles. With ``tau_b_mean`` (on/off thrusters): the on/off torque thin and light,
    its valve-period mean bold (the scale follows the mean)."""
    for i in range(tau_b.shape[1]):
        if tau_b_mean is not None:
            ax.plot(x, tau_b[:, i], color=f"C{i}", lw=0.5, alpha=0.35)
            ax.plot(x, tau_b_mean[:, i], color=f"C{i}", lw=1.8, label=f"τ_b,{_XYZ[i] if i < 3 else i} (period mean)")
            continue
        ax.plot(x, tau_b[:, i], color=f"C{i}", label=f"τ_b,{_XYZ[i] if i < 3 else i}")
    if tau_max is not None and np.all(np.isfinite(tau_max)):
        _limit_lines(ax, tau_max, [f"C{i}" for i in range(3)], "τ_b,max")
        _ylim_with(ax, tau_b if tau_b_mean is None else tau_b_mean, tau_max, pad=0.06)
    ax2 = ax.twinx()
    for j in range(tau_r.shape[1]):
        ax2.plot(x, tau_r[:, j], color=f"C{(3 + j) % 10}", ls="--", label=f"τ_r,{j + 1}")
    ax2.set_ylabel("wheel torque τ_r [Nm] (dashed)")
    _finish(ax, None, "thruster torque τ_b [Nm] (solid)", title)
    handles = [h for a in (ax, ax2) for h in a.get_lines() if not (h.get_label() or "_").startswith("_")]
    return ax2, handles


@_styled
def fig5_tasks(log: dict[str, np.ndarray], meta: dict, path: str | Path, post_time_scale: str = "symlog",
               linthresh_s: float = 1.0) -> Path:
    """Paper Fig. 5 for one run: 6 rows x 2 columns, approach (left) and post-grasp (right).

    Left column (approach phase, time t in s; red line = grasp):

    * (a.i) end-effector position ``ee_position`` (solid) vs desired ``ee_position_des``
      (dashed), x/y/z, m;
    * (a.ii) end-effector orientation as intrinsic XYZ Euler angles (phi, theta, psi), deg,
      actual ``ee_quaternion`` (solid) vs desired ``ee_quaternion_des`` (dashed), unwrapped;
    * (a.iii) position error norm ``ee_position_error_m``, m, log axis (zeros clipped);
    * (a.iv) orientation error ``ee_orientation_error_rad`` in deg, log axis (zeros clipped);
      both with the paper's Table III maximum as a dotted line when ``meta["scenario"]`` is
      "sim" or "hil";
    * (a.v) nullspace joint tracking error ``q_des - q`` per joint, deg;
    * (a.vi) base thruster torque ``base_torque`` (3 comps, solid, left axis, Nm) and wheel
      torques ``wheel_torque`` (r comps, dashed, right axis, Nm).

    Right column (post-grasp phase, time since the grasp in s; red line at 0 = grasp):

    * (b.i) interaction force ``F_c[:, :3]`` (ground truth, end-effector axes, N) with
      dashed limits +-F_c_max[0:3]; dotted thin: the controller's estimate ``F_c_estimate``;
    * (b.ii) interaction torque ``F_c[:, 3:]`` (Nm) with +-F_c_max[3:6], estimate dotted;
    * (b.iii) client linear velocity ``client_twist[:, :3]``, client body axes, m/s;
    * (b.iv) client angular velocity ``client_twist[:, 3:]``, client body axes, deg/s;
    * (b.v) joint speeds ``dq``, deg/s, symlog axis, with the +-0.1 deg/s settling threshold
      (and the settling instant, if reached, as a dotted vertical line);
    * (b.vi) ``base_torque`` with +-tau_b_max (``meta["tau_b_max_Nm"]``) and ``wheel_torque``.

    The post-grasp time axis is by default ``"symlog"``: linear over the first
    ``linthresh_s`` seconds after the grasp (the contact spike, which lasts a fraction of a
    second) and logarithmic after it (the settling over tens of seconds), so both are
    readable; ``post_time_scale="linear"`` gives the paper's linear axis. Without post-grasp
    samples the right column only says "no capture".
    """
    t, pre, post, t_g = _phases(log, meta)
    T = len(t)
    fig = _new_figure((14, 18))
    axes = fig.subplots(6, 2, squeeze=False)
    fig.subplots_adjust(left=0.065, right=0.935, bottom=0.03, top=0.945, hspace=0.52, wspace=0.34)
    fig.suptitle(_title(meta, "Fig. 5, tasks T1-T3"), fontsize=15, fontweight="bold", y=0.993)
    fig.text(0.27, 0.962, "APPROACH", ha="center", fontsize=13, fontweight="bold")
    fig.text(0.73, 0.962, "POST-GRASP", ha="center", fontsize=13, fontweight="bold")
    _fig5_left(axes[:, 0], log, meta, t, pre, T, t_g)
    _fig5_right(axes[:, 1], log, meta, t, post, T, t_g, post_time_scale, linthresh_s)
    return _save(fig, path)


def _fig5_left(ax: np.ndarray, log: dict, meta: dict, t: np.ndarray, m: np.ndarray, T: int,
               t_g: float | None) -> None:
    x = t[m]
    xl = "time t [s]"
    paper = PAPER_TABLE_III.get(str(meta.get("scenario", "")).lower(), {})

    def common(a: Axes) -> None:
        if t_g is not None:
            _grasp_line(a, t_g)
        _xlim_from(a, x, t_g)
        a.set_xlabel(xl)

    # (i) position
    p, pd = _vec(log, "ee_position", T, 3)[m], _vec(log, "ee_position_des", T, 3)[m]
    for i in range(3):
        ax[0].plot(x, p[:, i], color=f"C{i}", label=f"{_XYZ[i]}")
        ax[0].plot(x, pd[:, i], color=f"C{i}", ls="--", lw=1.8, alpha=0.75, label=f"{_XYZ[i]} des")
    common(ax[0])
    _finish(ax[0], xl, "EE position [m]", "(a.i) end-effector position: actual (solid), desired (dashed)")
    _top_legend(ax[0], ncol=7)
    # (ii) orientation
    e = _euler_deg(_vec(log, "ee_quaternion", T, 4)[m])
    ed = _align_branch(_euler_deg(_vec(log, "ee_quaternion_des", T, 4)[m]), e)
    for i, sym in enumerate(("φ", "θ", "ψ")):
        ax[1].plot(x, e[:, i], color=f"C{i}", label=sym)
        ax[1].plot(x, ed[:, i], color=f"C{i}", ls="--", lw=1.8, alpha=0.75, label=f"{sym} des")
    common(ax[1])
    _finish(ax[1], xl, "EE Euler angles XYZ [deg]",
            "(a.ii) end-effector orientation, intrinsic XYZ Euler: actual (solid), desired (dashed)")
    _top_legend(ax[1], ncol=7)
    # (iii) position error, (iv) orientation error
    for row, name, scale, unit, key, sym, color in (
            (2, "ee_position_error_m", 1.0, "m", "approach_max_ee_position_error_m", "‖e_p‖", "C0"),
            (3, "ee_orientation_error_rad", 180.0 / math.pi, "deg", "approach_max_ee_orientation_error_deg",
             "‖e_o‖", "C1")):
        y = _vec(log, name, T)[m, 0] * scale if name in log else np.full(x.shape, np.nan)
        ax[row].semilogy(x, _positive(y), color=color, lw=1.0, label=f"{sym} (max {np.nanmax(y):.2g} {unit})"
                         if np.any(np.isfinite(y)) else sym)
        if key in paper:
            ax[row].axhline(paper[key], color="0.3", ls=":", lw=1.3, label=f"paper max {paper[key]:g} {unit}")
        common(ax[row])
        what = "position error norm" if row == 2 else "orientation error (angle)"
        _finish(ax[row], xl, f"{'position' if row == 2 else 'orientation'} error [{unit}]",
                f"(a.{'iii' if row == 2 else 'iv'}) end-effector {what}, log scale")
        _top_legend(ax[row], ncol=4)
    # (v) joint tracking error
    eq = np.degrees(_vec(log, "q_des", T) - _vec(log, "q", T))[m]
    for j in range(eq.shape[1]):
        ax[4].plot(x, eq[:, j], color=f"C{j % 10}", label=f"q{j + 1}")
    common(ax[4])
    _finish(ax[4], xl, "q_des − q [deg]", "(a.v) nullspace joint tracking error")
    _top_legend(ax[4], ncol=min(eq.shape[1] + 1, 8))
    # (vi) torques
    tb, tb_mean, how = _thrust_torque(log, meta, t, T)
    ax2, handles = _torque_panel(ax[5], x, tb[m], _vec(log, "wheel_torque", T)[m],
                                 f"(a.vi) thruster torque τ_b {how}, wheels τ_r" if how else
                                 "(a.vi) thruster torque τ_b and reaction-wheel torques τ_r",
                                 None, None if tb_mean is None else tb_mean[m])
    common(ax[5])
    handles = handles + [h for h in ax[5].get_lines() if h.get_label() == "grasp"]
    _top_legend(ax[5], ncol=5, handles=handles, twin=ax2)


def _fig5_right(ax: np.ndarray, log: dict, meta: dict, t: np.ndarray, m: np.ndarray, T: int,
                t_g: float | None, scale: str, linthresh_s: float) -> None:
    titles = ["(b.i) interaction force F_c (EE axes)", "(b.ii) interaction torque (EE axes)",
              "(b.iii) client linear velocity (client body axes)",
              "(b.iv) client angular velocity (client body axes)",
              f"(b.v) joint speeds (settling threshold ±{SETTLING_SPEED_DEG:g} deg/s)",
              "(b.vi) thruster torque τ_b and reaction-wheel torques τ_r"]
    ylabels = ["force [N]", "torque [Nm]", "velocity [m/s]", "angular velocity [deg/s]",
               "dq [deg/s] (symlog)", "thruster torque τ_b [Nm] (solid)"]
    if t_g is None:
        for a, yl, ti in zip(ax, ylabels, titles):
            _no_capture(a, yl, ti)
        return
    x = t[m] - t_g
    xl = f"time since grasp [s] (grasp at t = {t_g:.2f} s)"
    if scale == "symlog":
        xl += f", linear < {linthresh_s:g} s, log after"
    Fmax = _fmax(meta)

    def common(a: Axes) -> None:
        _grasp_line(a, 0.0)
        _post_time_axis(a, scale, linthresh_s, x)
        a.set_xlabel(xl)

    # (i)/(ii) interaction wrench
    F = _vec(log, "F_c", T, 6)[m]
    Fe = _vec(log, "F_c_estimate", T)[m] if "F_c_estimate" in log else None
    for row, (sl, lim, sym) in enumerate(((slice(0, 3), Fmax[:3], "f"), (slice(3, 6), Fmax[3:], "τ"))):
        a = ax[row]
        comp = F[:, sl]
        for i in range(3):
            a.plot(x, comp[:, i], color=f"C{i}", label=f"{sym}_{_XYZ[i]}")
        if Fe is not None and Fe.shape[1] == 6:
            for i in range(3):
                a.plot(x, Fe[:, sl][:, i], color=f"C{i}", ls=":", lw=1.0,
                       label="estimate (dotted)" if i == 0 else None)
        if np.all(np.isfinite(lim)):
            _limit_lines(a, lim, [f"C{i}" for i in range(3)], f"{sym}_max")
            _ylim_with(a, comp, lim, pad=0.06)
        common(a)
        _finish(a, xl, ylabels[row], titles[row])
        _top_legend(a, ncol=4)
    # (iii)/(iv) client twist
    V = _vec(log, "client_twist", T, 6)[m]
    for i in range(3):
        ax[2].plot(x, V[:, i], color=f"C{i}", label=f"v_{_XYZ[i]}")
        ax[3].plot(x, np.degrees(V[:, 3 + i]), color=f"C{i}", label=f"ω_{_XYZ[i]}")
    for row in (2, 3):
        common(ax[row])
        _finish(ax[row], xl, ylabels[row], titles[row])
        _top_legend(ax[row], ncol=4)
    # (v) joint speeds
    dq = np.degrees(_vec(log, "dq", T))[m]
    for j in range(dq.shape[1]):
        ax[4].plot(x, dq[:, j], color=f"C{j % 10}", label=f"dq{j + 1}")
    ax[4].set_yscale("symlog", linthresh=SETTLING_SPEED_DEG / 10, linscale=0.6)
    top = float(np.nanmax(np.abs(dq))) if dq.size and np.any(np.isfinite(dq)) else 1.0
    decades = [SETTLING_SPEED_DEG * 10.0 ** k for k in range(0, max(1, int(np.ceil(np.log10(
        max(top, SETTLING_SPEED_DEG) / SETTLING_SPEED_DEG))) + 1))]
    ax[4].yaxis.set_major_locator(FixedLocator(sorted([-v for v in decades] + [0.0] + decades)))
    ax[4].yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    for sgn in (1, -1):
        ax[4].axhline(sgn * SETTLING_SPEED_DEG, color="k",
                      label=f"±{SETTLING_SPEED_DEG:g} deg/s" if sgn > 0 else None, **_LIMIT_STYLE)
    above = np.any(np.abs(dq) >= SETTLING_SPEED_DEG, axis=1)
    if dq.size and not above[-1]:
        idx = np.flatnonzero(above)
        ts = float(x[idx[-1] + 1]) if idx.size else float(x[0])
        ax[4].axvline(ts, color="k", ls=":", lw=1.4, label=f"settled at {ts:.1f} s")
    elif dq.size:
        ax[4].plot([], [], " ", label="not settled by the end")
    common(ax[4])
    _finish(ax[4], xl, ylabels[4], titles[4])
    _top_legend(ax[4], ncol=5)
    # (vi) torques
    tb, tb_mean, how = _thrust_torque(log, meta, t, T)
    ax2, handles = _torque_panel(ax[5], x, tb[m], _vec(log, "wheel_torque", T)[m],
                                 f"(b.vi) thruster torque τ_b {how}, wheels τ_r" if how else titles[5], _taumax(meta),
                                 None if tb_mean is None else tb_mean[m])
    common(ax[5])
    handles = handles + [h for h in ax[5].get_lines() if h.get_label() == "grasp"]
    _top_legend(ax[5], ncol=5, handles=handles, twin=ax2)


# ------------------------------------------------------------------------------------------
# Fig. 6
# ------------------------------------------------------------------------------------------
@_styled
def fig6_momentum(log: dict[str, np.ndarray], meta: dict, path: str | Path) -> Path:
    """Paper Fig. 6: momentum of the system over the whole run (time t in s).

    * top: total linear momentum ``momentum_linear`` (x/y/z components and norm), N s;
    * bottom: angular momentum about the system CoM, N m s: total ``momentum_angular``
      (norm, thick, and x/y/z components, thin), the part stored in the reaction wheels
      ``momentum_wheels`` (norm, dashed), and the bodies' share = total - wheels (norm,
      dash-dotted).

    All in world axes; "total" covers the servicer and the client (before the grasp the
    client's own spin is part of it). A red vertical line marks the grasp.
    """
    t, _, post, t_g = _phases(log, meta)
    T = len(t)
    fig = _new_figure((12, 8.5))
    ax = fig.subplots(2, 1, sharex=True)
    p = _vec(log, "momentum_linear", T, 3)
    for i in range(3):
        ax[0].plot(t, p[:, i], color=f"C{i}", lw=1.0, label=f"p_{_XYZ[i]}")
    ax[0].plot(t, np.linalg.norm(p, axis=1), color="k", lw=2.0, label="‖p‖")
    L = _vec(log, "momentum_angular", T, 3)
    hw = _vec(log, "momentum_wheels", T, 3)
    for i in range(3):
        ax[1].plot(t, L[:, i], color=f"C{i}", lw=1.0, label=f"L_{_XYZ[i]} (total)")
    ax[1].plot(t, np.linalg.norm(L, axis=1), color="k", lw=2.0, label="‖L‖ total")
    ax[1].plot(t, np.linalg.norm(hw, axis=1), color="C4", lw=2.0, ls="--", label="‖h_w‖ wheels")
    ax[1].plot(t, np.linalg.norm(L - hw, axis=1), color="C5", lw=2.0, ls="-.",
               label="‖L − h_w‖ bodies")
    for a in ax:
        if t_g is not None:
            _grasp_line(a, t_g)
        _xlim_from(a, t, t_g)
    _finish(ax[0], None, "linear momentum [N s]", "total linear momentum (world axes)")
    _finish(ax[1], "time t [s]", "angular momentum [N m s]",
            "angular momentum about the system CoM (world axes): total, wheels, bodies")
    fig.suptitle(_title(meta, "Fig. 6, momentum"), fontsize=14, fontweight="bold")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    _top_legend(ax[0], ncol=5)
    _top_legend(ax[1], ncol=4)
    return _save(fig, path)


# ------------------------------------------------------------------------------------------
# comparison
# ------------------------------------------------------------------------------------------
@_styled
def fig_comparison(logs: dict[str, dict[str, np.ndarray]], meta: dict, path: str | Path,
                   post_time_scale: str = "symlog", linthresh_s: float = 1.0, metrics: dict | None = None) -> Path:
    """Post-grasp interaction-wrench ratios of several variants (e.g. "with QP", "without QP").

    * top: force ratio  max_{i=x,y,z} |F_c,i| / F_c,max,i (dimensionless);
    * bottom: torque ratio max_{i=x,y,z} |tau_c,i| / F_c,max,3+i (dimensionless);

    vs time since each variant's grasp (its first post-grasp sample), in s, one line per
    variant (legend shows its peak ratio), with the limit 1.0 as a dashed black line.
    ``F_c`` is the ground-truth wrench and ``meta["F_c_max"]`` the 6-list of limits.
    The legend's peaks are the exact control-rate peaks (``metrics[name]`` of metrics.json, else
    the log's ``peak_force_ratio``/``peak_torque_ratio`` columns), the same figures as the
    ``compare`` table; the curves are the logged samples (every ``log_every``-th step), whose
    maximum may be a little lower.
    Variants without post-grasp samples are listed in the legend as "no capture". The time
    axis is ``"symlog"`` by default (linear over the first ``linthresh_s`` seconds, where the
    contact spike is, logarithmic after) or ``"linear"``.
    """
    Fmax = _fmax(meta)
    fig = _new_figure((12, 8.5))
    ax = fig.subplots(2, 1, sharex=True)
    xs = []
    for k, (name, log) in enumerate(logs.items()):
        t = np.asarray(log["t"], dtype=float)
        post = np.asarray(log["post_grasp"], dtype=float) > 0.5
        c = f"C{k % 10}"
        if not np.any(post):
            for a in ax:
                a.plot([], [], color=c, label=f"{name}: no capture")
            continue
        x = t[post] - t[post][0]
        xs.append(x)
        R = np.abs(np.asarray(log["F_c"], dtype=float)[post]) / Fmax
        m = (metrics or {}).get(name) or {}
        for a, r, key in zip(ax, (R[:, :3].max(axis=1), R[:, 3:].max(axis=1)), ("force_ratio", "torque_ratio")):
            peak = m.get(f"post_grasp_max_{key}")
            if peak is None and f"peak_{key}" in log:
                peak = float(np.nanmax(np.asarray(log[f"peak_{key}"], dtype=float)[post]))
            if peak is None:
                label = f"{name} (peak {np.nanmax(r):.2f}, logged samples)"
            else:
                label = f"{name} (peak {peak:.2f} at the control rate)"
            a.plot(x, r, color=c, lw=1.4, label=label)
    for a in ax:
        a.axhline(1.0, color="k", label="limit (ratio = 1)", **_LIMIT_STYLE)
        _grasp_line(a, 0.0)
        _post_time_axis(a, post_time_scale, linthresh_s, np.concatenate(xs) if xs else np.zeros(1))
        a.set_ylim(bottom=0.0)
    xl = "time since grasp [s]" + (f" (linear < {linthresh_s:g} s, log after)" if post_time_scale == "symlog" else "")
    _finish(ax[0], None, "max_i |f_i| / f_max,i [–]", "interaction force ratio (post-grasp, ground truth F_c)")
    _finish(ax[1], xl, "max_i |τ_i| / τ_max,i [–]", "interaction torque ratio (post-grasp, ground truth F_c)")
    fig.suptitle(f"Interaction-wrench limits: {len(logs)} runs of {meta.get('scenario', '?')} compared",
                 fontsize=14, fontweight="bold")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    for a in ax:
        _top_legend(a, ncol=2)
    return _save(fig, path)


def save_all(log: dict[str, np.ndarray], meta: dict, out_dir: str | Path) -> list[Path]:
    """Write ``fig5_tasks.png`` and ``fig6_momentum.png`` into ``out_dir`` (created if needed)
    and return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [fig5_tasks(log, meta, out / "fig5_tasks.png"), fig6_momentum(log, meta, out / "fig6_momentum.png")]
