"""Campaign figures: the paper's Fig. 7 (gain sensitivity, client uncertainty) and a variant
comparison, drawn from a campaign's case table (list of row dicts, see orbitgrasp.studies.campaign)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def _num(r, k):
    v = r.get(k)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return math.nan
    return v


def _save(fig, path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=130)
    return Path(path)


def fig_gain_sensitivity(rows: list[dict], path) -> Path:
    """Approach errors and post-grasp settling time against the gain scale (Fig. 7 a, b)."""
    rows = sorted([r for r in rows if r.get("status") == "ok"], key=lambda r: _num(r, "gain_scale"))
    g = np.array([_num(r, "gain_scale") for r in rows]) * 100
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    a1, a2, a3 = fig.subplots(1, 3)
    a1.semilogy(g, [_num(r, "approach_max_ee_position_error_m") for r in rows], "o-", label="position")
    a1.axhline(1e-4, color="k", ls="--", lw=1, label="paper bound 1e-4 m")
    a1.set(xlabel="gain scale [% of Table II]", ylabel="max EE position error [m]", title="(a) approach: end effector")
    a2.semilogy(g, [_num(r, "approach_max_ee_orientation_error_deg") for r in rows], "o-", label="orientation", color="tab:orange")
    a2.semilogy(g, [_num(r, "approach_max_joint_tracking_error_deg") for r in rows], "s-", label="joints (any axis)", color="tab:green")
    a2.axhline(1e-2, color="k", ls="--", lw=1, label="paper bound 1e-2 deg")
    a2.set(xlabel="gain scale [% of Table II]", ylabel="max error [deg]", title="(a) approach: orientation and joints")
    ts = np.array([_num(r, "post_grasp_settling_time_s") for r in rows])
    settled = np.isfinite(ts)
    a3.plot(g[settled], ts[settled], "o-", color="tab:red", label="settled")
    unsettled = ~settled & np.array([r.get("captured") in (True, 1, 1.0, "True") for r in rows])
    missed = ~settled & ~unsettled
    top = float(np.nanmax(ts)) * 1.15 if settled.any() else 1.0
    if unsettled.any():  # not dropped: marked at the top, the x-range keeps every case
        a3.plot(g[unsettled], np.full(unsettled.sum(), top), "x", color="k", ms=9, mew=2,
                label="not settled by the end of the case")
    if missed.any():
        a3.plot(g[missed], np.full(missed.sum(), top), "v", color="gray", ms=8, label="no capture")
    if not settled.any():
        a3.text(0.5, 0.5, "no case settled (every joint < 0.1 deg/s)\nwithin its simulated time", ha="center",
                va="center", transform=a3.transAxes, fontsize=10)
        a3.set_yticks([])
    if len(g):
        pad = max(2.0, 0.04 * (g.max() - g.min()))
        a3.set_xlim(g.min() - pad, g.max() + pad)
    a3.set(xlabel="gain scale [% of Table II]", ylabel="settling time after grasp [s]", title="(b) post-grasp settling (<0.1 deg/s)")
    if unsettled.any() or missed.any() or settled.any():
        a3.legend(fontsize=8)
    for a in (a1, a2, a3):
        a.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=8)
    a2.legend(fontsize=8)
    return _save(fig, path)


#: above this many samples Fig. 7 c shows the sorted ratios instead of one bar pair per sample
BAR_SAMPLES = 60


def _max_relative(rows: list[dict]) -> float:
    """The largest relative client error of the samples (mass, moments, CoM), e.g. 0.2."""
    out = 0.0
    for r in rows:
        for key in ("mass_rel", "inertia_rel", "com_rel"):
            v = r.get(key)
            vals = v if isinstance(v, (list, tuple)) else [v]
            for x in vals:
                try:
                    out = max(out, abs(float(x)))
                except (TypeError, ValueError):
                    pass
    return out


def fig_uncertainty(rows: list[dict], path, F_max_label: str = "") -> Path:
    """Interaction-threshold violation per client-uncertainty sample (Fig. 7 c); with more than
    :data:`BAR_SAMPLES` samples, the violations sorted (an empirical distribution) instead."""
    rows = sorted([r for r in rows if r.get("status") == "ok"], key=lambda r: _num(r, "sample"))
    k = np.array([_num(r, "sample") for r in rows])
    f = np.array([_num(r, "post_grasp_max_force_ratio") for r in rows])
    t = np.array([_num(r, "post_grasp_max_torque_ratio") for r in rows])
    vf, vt = 100 * (f - 1), 100 * (t - 1)
    rel = _max_relative(rows)
    span = f"+-{100 * rel:.0f} %" if rel > 0 else "(no error)"
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    a1, a2 = fig.subplots(1, 2, width_ratios=[3, 1])
    if len(rows) <= BAR_SAMPLES:
        w = 0.4
        a1.bar(k - w / 2, vf, w, label="force")
        a1.bar(k + w / 2, vt, w, label="torque")
        a1.set(xlabel="sample")
        what = "per sample"
    else:
        q = (np.arange(len(rows)) + 0.5) / max(len(rows), 1) * 100
        a1.plot(q, np.sort(vf), label="force")
        a1.plot(q, np.sort(vt), label="torque")
        a1.set(xlabel=f"samples at or below [%] (of {len(rows)})")
        what = f"sorted, {len(rows)} samples"
    a1.axhline(3.0, color="k", ls="--", lw=1, label="paper: at most +3 %")
    a1.axhline(0.0, color="gray", lw=0.8)
    a1.set(ylabel="max |F_c,i| / F_c,max,i - 1 [%]",
           title=f"(c) client mass, inertia, CoM off by up to {span}: threshold violation, {what} {F_max_label}")
    a1.legend(fontsize=8)
    a1.grid(True, alpha=0.3)
    a2.boxplot([vf[np.isfinite(vf)], vt[np.isfinite(vt)]], tick_labels=["force", "torque"])
    a2.axhline(3.0, color="k", ls="--", lw=1)
    a2.set(ylabel="[%]", title="distribution")
    a2.grid(True, alpha=0.3)
    return _save(fig, path)


_LABEL_PARTS = (("variant", "{}"), ("gain_scale", "gains x{:g}"), ("client_spin_rate_deg_s", "{:g} deg/s"),
                ("client_spin_axis", "axis {}"), ("sample", "sample {:.0f}"))


def case_labels(rows: list[dict]) -> list[str]:
    """A label per case naming every parameter that differs between the cases (variant, gain
    scale, spin, sample), so that no two bars of different cases look alike."""
    parts = [k for k, _ in _LABEL_PARTS if len({str(r.get(k)) for r in rows}) > 1] or ["variant"]
    fmt = dict(_LABEL_PARTS)
    out = []
    for r in rows:
        bits = []
        for k in parts:
            v = r.get(k)
            if v is None or (isinstance(v, float) and math.isnan(v)):
                continue
            try:
                bits.append(fmt[k].format(v))
            except (TypeError, ValueError):
                bits.append(f"{k} {v}")
        out.append(", ".join(bits))
    return out


def fig_variants(rows: list[dict], path) -> Path:
    """Variants side by side: interface load, manipulability, base-client distance, thrusters."""
    rows = [r for r in rows if r.get("status") == "ok"]
    names = case_labels(rows)
    x = np.arange(len(rows))
    fig = Figure(figsize=(14, 4.2), layout="constrained")
    axs = fig.subplots(1, 4)
    specs = [
        ("post_grasp_max_force_ratio", "post_grasp_max_torque_ratio", "max |F_c,i|/F_c,max,i", "interface load (1 = limit)"),
        ("approach_min_manipulability", None, "min sqrt(det(J_m J_m^T))", "arm manipulability, approach"),
        ("min_base_client_distance_m", None, "[m]", "min base-client distance"),
        ("approach_max_thruster_torque_Nm", "post_grasp_max_thruster_torque_Nm", "[Nm]", "max thruster torque"),
    ]
    for ax, (k1, k2, ylab, title) in zip(axs, specs):
        w = 0.4 if k2 else 0.6
        ax.bar(x - (w / 2 if k2 else 0), [_num(r, k1) for r in rows], w, label=k1.split("_")[0] if k2 else None)
        if k2:
            ax.bar(x + w / 2, [_num(r, k2) for r in rows], w, label="post-grasp" if "thruster" in k2 else "torque")
            ax.legend(["approach" if "thruster" in k1 else "force", "post-grasp" if "thruster" in k2 else "torque"], fontsize=8)
        if k1 == "post_grasp_max_force_ratio":
            ax.axhline(1.0, color="k", ls="--", lw=1)
        ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
        ax.set(ylabel=ylab, title=title)
        ax.grid(True, axis="y", alpha=0.3)
    return _save(fig, path)


def campaign_figures(rows: list[dict], out: Path) -> list[Path]:
    """The figures that fit what a campaign varied."""
    out = Path(out)
    paths = []
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return paths
    if len({_num(r, "gain_scale") for r in ok}) > 1:
        paths.append(fig_gain_sensitivity(ok, out / "fig7_gains.png"))
    if any("sample" in r and r.get("sample") is not None and not (isinstance(r.get("sample"), float) and math.isnan(r["sample"])) for r in ok):
        paths.append(fig_uncertainty(ok, out / "fig7_uncertainty.png"))
    if len({str(r.get("variant")) for r in ok}) > 1:
        paths.append(fig_variants(ok, out / "variants.png"))
    return paths
