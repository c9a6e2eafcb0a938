"""Fly the flight-like sensors and estimators of ``orbitgrasp.sensing`` on a scenario's client and
base, open loop (no controller: the client tumbles torque-free, the base is held at its initial
pose, as it nearly is during the approach), and print how well the estimates track the truth.

    python examples/sensing_demo.py                          # SIM client, default sensors, 5 seeds
    python examples/sensing_demo.py hard/tumbling --plot client_estimate.png
    python examples/sensing_demo.py hil --latency 0.15 --rate 5

Client: the pose sensor (rate, latency, noise, outliers, dropouts of
``ClientPoseSensor``) feeds the error-state EKF, which starts from a guess off by a draw from its
initial covariance; the estimate is read at every 10 ms plant step (``covariance=False`` at the
control rate would be the same state). Base: star tracker and gyro feed the MEKF. Printed: the
errors at the approach time ``t_a`` (where the capture starts) and their maxima over
``[t_a / 4, t_a]``, the grasp point's error (bounded by the position error plus the attitude error times the handle's
lever), the consistency (the fraction of the error components inside their 3-sigma bounds, 99.7 %
for a consistent filter, and the mean NEES, 12 for a consistent filter), and the outliers rejected.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
import pinocchio as pin

from orbitgrasp.errors import OrbitgraspError
from orbitgrasp.reference import ClientMotionPredictor
from orbitgrasp.scenario import load_scenario
from orbitgrasp.sensing import (
    AttitudeFilter,
    AttitudeMeasurement,
    ClientFilter,
    ClientFilterSettings,
    ClientPoseSensor,
    Gyro,
    GyroSample,
    PoseMeasurement,
    StarTracker,
    consistency,
)
from orbitgrasp.spatial import exp_so3, quat_xyzw_from_rotation, rotation_from_quat_xyzw


def fly_client(scn, spec: ClientPoseSensor, settings: ClientFilterSettings, seed: int, dt: float = 0.01):
    c = scn.client
    t_end = scn.approach_time
    pred = ClientMotionPredictor(c.body.inertia, c.grasp_rotation, c.grasp_translation, 0.0, scn.client_position0,
                                 quat_xyzw_from_rotation(scn.client_rotation0), scn.client_twist0, t_end + 1.0)
    R_B, p_B = scn.base_rotation0, scn.base_position0
    rng = np.random.default_rng(seed)
    m0 = pred.client(0.0)
    e0 = rng.multivariate_normal(np.zeros(12), settings.initial_covariance())
    R_guess = m0.R @ exp_so3(-e0[3:6])
    f = ClientFilter(c.body.inertia, 0.0, m0.p - e0[:3], quat_xyzw_from_rotation(R_guess),
                     np.r_[R_guess.T @ (m0.v[:3] - e0[6:9]), m0.R.T @ m0.v[3:] - e0[9:]], settings=settings)
    proc = spec.process(rng)
    rows = []
    n_out = n_out_rejected = 0
    for k in range(1, int(round(t_end / dt)) + 1):
        t = k * dt
        m = pred.client(t)
        for s in proc.step(t, (R_B.T @ (m.p - p_B), R_B.T @ m.R)):
            meas = PoseMeasurement.from_relative(s.t, s.values["position"], s.values["quaternion"], spec.covariance(), R_B, p_B)
            res = f.update(meas)
            n_out += s.outlier
            n_out_rejected += s.outlier and not res.accepted
        e = f.estimate(t)
        rows.append((t, e.error(m.p, m.R, m.v[:3], m.R.T @ m.v[3:]), e.covariance))
    return f, rows, n_out, n_out_rejected


def fly_base(scn, gyro: Gyro, st: StarTracker, seed: int, dt: float = 0.002):
    rng = np.random.default_rng(1000 + seed)
    R = scn.base_rotation0
    f = AttitudeFilter(gyro, st, 0.0, quat_xyzw_from_rotation(R @ exp_so3(rng.normal(0.0, math.radians(1.0), 3))))
    gp, sp = gyro.process(rng), st.process(rng)
    rows = []
    for k in range(1, int(round(scn.approach_time / dt)) + 1):
        t = k * dt
        for s in gp.step(t, np.zeros(3)):
            f.gyro(GyroSample(s.t, s.values["rate"]))
        for s in sp.step(t, R):
            f.update(AttitudeMeasurement(s.t, rotation_from_quat_xyzw(s.values["quaternion"]), st.covariance()))
        if k % 50 == 0:
            e = f.estimate(t)
            rows.append((t, np.r_[e.attitude_error(R), gp.bias - e.bias], e.covariance))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", nargs="?", default="sim")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--rate", type=float, help="pose sensor rate, Hz (default: the model's)")
    ap.add_argument("--latency", type=float, help="pose sensor latency, s")
    ap.add_argument("--angular-noise", type=float, help="filter angular acceleration noise, rad/s^2/sqrt(Hz)")
    ap.add_argument("--plot", help="write a PNG of the first seed's client errors with their 3-sigma bounds")
    a = ap.parse_args(argv)
    try:
        scn = load_scenario(a.scenario)
        spec = ClientPoseSensor(**{k: v for k, v in (("rate_hz", a.rate), ("latency_s", a.latency)) if v is not None})
        settings = ClientFilterSettings(**({} if a.angular_noise is None else {"angular_acceleration_noise_rad_s2_rt_hz": a.angular_noise}))
    except (OrbitgraspError, ValueError) as e:
        print(f"error: {e}".splitlines()[0], file=sys.stderr)
        return 2
    lever = float(np.linalg.norm(scn.client.grasp_translation))
    t_a = scn.approach_time
    print(f"{scn.name}: client pose sensor {spec.rate_hz:g} Hz, {1e3 * spec.latency_s:g} ms, {1e3 * spec.position_noise_m:g} mm / "
          f"{spec.attitude_noise_deg:g} deg, outliers {spec.outlier_probability:.0%}, dropouts {spec.dropout_probability:.0%} "
          f"(bursts of {spec.dropout_burst_samples:g}); client spin {np.degrees(np.linalg.norm(scn.client_twist0[3:])):.3g} deg/s; "
          f"grasp lever {lever:.2f} m; approach time {t_a:g} s")
    print("seed | client at t_a: pos mm, att deg, grasp pt mm | max over [t_a/4, t_a]: pos mm, att deg | inside 3-sigma, NEES (12 dof) | outliers rejected | base att arcsec, bias err deg/h at t_a")
    first = None
    for seed in range(a.seeds):
        f, rows, n_out, n_rej = fly_client(scn, spec, settings, seed)
        t = np.array([r[0] for r in rows])
        err = np.array([r[1] for r in rows])
        cov = np.array([r[2] for r in rows])
        nees, inside = consistency(err, cov)
        w = t >= t_a / 4
        pos, att = np.linalg.norm(err[:, :3], axis=1), np.linalg.norm(err[:, 3:6], axis=1)
        brows = fly_base(scn, Gyro(), StarTracker(), seed)
        be = brows[-1][1]
        print(f"{seed:4d} | {1e3 * pos[-1]:.2f}, {math.degrees(att[-1]):.3f}, {1e3 * (pos[-1] + lever * att[-1]):.2f} | "
              f"{1e3 * pos[w].max():.2f}, {math.degrees(att[w].max()):.3f} | {inside.mean():.1%}, {nees.mean():.1f} | {n_rej}/{n_out} | "
              f"{math.degrees(np.linalg.norm(be[:3])) * 3600:.1f}, {np.linalg.norm(be[3:]) / (math.pi / 180 / 3600):.2f}")
        if first is None:
            first = (t, err, cov)
    if a.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        t, err, cov = first
        sig = np.sqrt(np.einsum("nii->ni", cov))
        fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
        blocks = [(0, 1e3, "position error, mm (W)"), (3, 180 / math.pi, "attitude error, deg (client axes)"),
                  (6, 1e3, "velocity error, mm/s (W)"), (9, 180 / math.pi, "angular velocity error, deg/s (client axes)")]
        for ax, (i0, k, label) in zip(axes.ravel(), blocks):
            for j, c in zip(range(3), ("C0", "C1", "C2")):
                ax.plot(t, k * err[:, i0 + j], c, lw=0.8, label="xyz"[j])
            bound = 3 * k * sig[:, i0:i0 + 3].max(axis=1)
            ax.plot(t, bound, "0.35", lw=0.8, ls="--", label="3 sigma")
            ax.plot(t, -bound, "0.35", lw=0.8, ls="--")
            ax.set_title(label, fontsize=10)
            lim = 4 * k * np.percentile(sig[len(t) // 4:, i0:i0 + 3], 95)
            ax.set_ylim(-lim, lim)
            ax.grid(alpha=0.3)
        axes[0, 0].legend(loc="upper right", fontsize=8)
        for ax in axes[1]:
            ax.set_xlabel("t, s")
        fig.suptitle(f"{scn.name}: client estimate error (solid) and its 3-sigma bound (dashed, largest of the three axes), seed 0; "
                     f"{spec.rate_hz:g} Hz, {1e3 * spec.latency_s:g} ms latency", fontsize=10)
        fig.tight_layout()
        fig.savefig(a.plot, dpi=110)
        print(f"wrote {a.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
