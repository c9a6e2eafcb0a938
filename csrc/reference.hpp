// The approach references of orbitgrasp/reference.py (Sec. IV) evaluated in C++: the client's
// predicted free motion (the DOP853 dense output of Euler's equations, whose segments scipy
// integrated in Python and handed over here as polynomial coefficients, and the uniform motion of
// its CoM, or in orbit its Clohessy-Wiltshire motion: orbit/relative_motion.py
// CWRelativeMotion.state), the grasp frame on it, the approach trajectory T_d(t) = T_g(tau(t)) T_off(s(t)) (time
// warp p(u) and quintic blend s(u)) and the joint quintic. The Python classes are the readable
// reference: every expression below is theirs, with the same operations in the same order
// (ClientMotionPredictor._attitude, _grasp_state, ApproachTrajectory.__call__, JointTrajectory);
// tests/test_reference.py checks that both agree. Plain doubles; matrices row-major 3x3.
// World axes, SI units (s, m, rad).

#pragma once

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace orbitgrasp {

struct ApproachReferenceData {
  // the dense output: segment k covers (ts[k], ts[k + 1]] with (t_old[k], h[k]) and, per state
  // (qx, qy, qz, qw, w_b), the 8 numbers (F_6, ..., F_0, y_old) of scipy's Dop853DenseOutput
  std::vector<double> ts, t_old, h, coef;
  double t0 = 0, horizon = 0;
  std::vector<double> I, neg_I_inv, R_cg, p_cg, p0, v0;  // predictor constants (9, 9, 9, 3, 3, 3)
  double t_a = 1;                                        // approach (ApproachTrajectory)
  std::vector<double> p_off0, phi0, axis, axis_outer;    // (3, 3, 3, 9)
  double angle0 = 0;
  std::vector<double> q0, dq;  // joints (JointTrajectory): q0 and q_goal - q0
  double joint_t0 = 0, joint_t_a = 1;
  // in orbit (CWRelativeMotion): mean motion (0: uniform CoM motion), its t0, R_WH(t0) (9,
  // row-major) and the Hill state [rho; rho'] at t0 (6)
  double com_n = 0, com_t0 = 0;
  std::vector<double> com_R0, com_x0;
};

class ApproachReference {
 public:
  explicit ApproachReference(ApproachReferenceData d) : d_(std::move(d)) {
    const std::size_t nseg = d_.t_old.size();
    auto need = [](const std::vector<double>& v, std::size_t n, const char* name) {
      if (v.size() != n) throw std::invalid_argument(std::string("ApproachReference: ") + name + " has the wrong size");
    };
    if (nseg == 0) throw std::invalid_argument("ApproachReference: no dense-output segment");
    need(d_.ts, nseg + 1, "ts");
    need(d_.h, nseg, "h");
    need(d_.coef, nseg * 7 * 8, "coef");
    need(d_.I, 9, "I");
    need(d_.neg_I_inv, 9, "neg_I_inv");
    need(d_.R_cg, 9, "R_cg");
    need(d_.axis_outer, 9, "axis_outer");
    for (const auto* v : {&d_.p_cg, &d_.p0, &d_.v0, &d_.p_off0, &d_.phi0, &d_.axis}) need(*v, 3, "a 3-vector");
    need(d_.dq, d_.q0.size(), "dq");
    if (d_.com_n != 0) {
      need(d_.com_R0, 9, "com_R0");
      need(d_.com_x0, 6, "com_x0");
    }
    t_a2_ = std::pow(d_.t_a, 2.0);
    joint_t_a2_ = std::pow(d_.joint_t_a, 2.0);
  }

  std::size_t n() const { return d_.q0.size(); }
  double t0() const { return d_.t0; }
  double t_a() const { return d_.t_a; }

  // The approach reference at time t: R (9, row-major), p (3), v = [v; w] (6), a (6), and the
  // joint reference q, dq, ddq (n each).
  void eval(double t, double* R, double* p, double* v, double* a, double* q, double* dq, double* ddq) {
    ee(t, R, p, v, a);
    joints(t, q, dq, ddq);
  }

  // ApproachTrajectory.__call__
  void ee(double t, double* Rout, double* pout, double* vout, double* aout) {
    const double ta = d_.t_a;
    const double u = (t - d_.t0) / ta;
    if (u >= 1.0) {
      double Rg[9], p[3], v[3], w[3], a[3], dw[3];
      grasp_state(d_.t0 + ta * u, Rg, p, v, w, a, dw);
      for (int i = 0; i < 9; ++i) Rout[i] = Rg[i];
      for (int i = 0; i < 3; ++i) {
        pout[i] = p[i];
        vout[i] = v[i];
        vout[3 + i] = w[i];
        aout[i] = a[i];
        aout[3 + i] = dw[i];
      }
      return;
    }
    double tw, dtw, ddtw, s, ds, dds;
    time_warp(u, tw, dtw, ddtw);
    quintic_blend(u, s, ds, dds);
    const double dtau = dtw, ddtau = ddtw / ta;
    ds = ds / ta;
    dds = dds / t_a2_;
    double R[9], p[3], v[3], w[3], a[3], dw[3];
    grasp_state(d_.t0 + ta * tw, R, p, v, w, a, dw);
    const double dtau2 = std::pow(dtau, 2.0);
    double wA[3], dwA[3], vA[3], aA[3];
    for (int i = 0; i < 3; ++i) {
      wA[i] = w[i] * dtau;
      dwA[i] = dw[i] * dtau2 + w[i] * ddtau;
      vA[i] = v[i] * dtau;
      aA[i] = a[i] * dtau2 + v[i] * ddtau;
    }
    double q[3], e[3];
    mv(R, d_.p_off0.data(), q);
    mv(R, d_.phi0.data(), e);
    const double oms = 1 - s;
    double r[3], dr[3], ddr[3], w_off[3], dw_off[3];
    for (int i = 0; i < 3; ++i) {
      r[i] = oms * q[i];
      dr[i] = -ds * q[i];
      ddr[i] = -dds * q[i];
      w_off[i] = -ds * e[i];
      dw_off[i] = -dds * e[i];
    }
    double wr[3], dwr[3], wdr[3], ww_off[3], wwr[3];
    cross(wA, r, wr);
    cross(dwA, r, dwr);
    cross(wA, dr, wdr);
    cross(wA, w_off, ww_off);
    cross(wA, wr, wwr);
    double Ro[9];
    offset_rotation(s, Ro);
    mm(R, Ro, Rout);
    for (int i = 0; i < 3; ++i) {
      pout[i] = p[i] + r[i];
      vout[i] = vA[i] + wr[i] + dr[i];
      vout[3 + i] = wA[i] + w_off[i];
      aout[i] = aA[i] + dwr[i] + wwr[i] + 2 * wdr[i] + ddr[i];
      aout[3 + i] = dwA[i] + ww_off[i] + dw_off[i];
    }
  }

  // JointTrajectory.__call__
  void joints(double t, double* q, double* dq, double* ddq) const {
    const std::size_t n = d_.q0.size();
    const double u = (t - d_.joint_t0) / d_.joint_t_a;
    if (u <= 0.0 || u >= 1.0) {
      for (std::size_t i = 0; i < n; ++i) {
        q[i] = u <= 0.0 ? d_.q0[i] : d_.q0[i] + d_.dq[i];
        dq[i] = 0.0;
        ddq[i] = 0.0;
      }
      return;
    }
    double s, ds, dds;
    quintic_blend(u, s, ds, dds);
    const double k1 = ds / d_.joint_t_a, k2 = dds / joint_t_a2_;
    for (std::size_t i = 0; i < n; ++i) {
      q[i] = d_.dq[i] * s + d_.q0[i];
      dq[i] = d_.dq[i] * k1;
      ddq[i] = d_.dq[i] * k2;
    }
  }

  // ClientMotionPredictor._grasp_state (uniform CoM motion, or CW in orbit)
  void grasp_state(double t, double* Rg, double* p, double* v, double* w, double* a, double* dw) {
    double Rc[9];
    attitude(t, Rc, w, dw);
    double r[3], wr[3], dwr[3], wwr[3];
    mv(Rc, d_.p_cg.data(), r);
    cross(w, r, wr);
    cross(dw, r, dwr);
    cross(w, wr, wwr);
    const double dt = t - d_.t0;
    mm(Rc, d_.R_cg.data(), Rg);
    if (d_.com_n != 0) {  // in orbit
      double pc[3], vc[3], ac[3];
      cw_state(t, pc, vc, ac);
      for (int i = 0; i < 3; ++i) {
        p[i] = pc[i] + r[i];
        v[i] = vc[i] + wr[i];
        a[i] = ac[i] + dwr[i] + wwr[i];
      }
      return;
    }
    for (int i = 0; i < 3; ++i) {
      const double pc = d_.p0[i] + d_.v0[i] * dt;
      p[i] = pc + r[i];
      v[i] = d_.v0[i] + wr[i];
      a[i] = 0.0 + dwr[i] + wwr[i];
    }
  }

  // CWRelativeMotion.state: the CoM's position, velocity, acceleration in W at time t
  void cw_state(double t, double* p, double* v, double* a) const {
    const double n = d_.com_n, tau = t - d_.com_t0;
    const double* x0v = d_.com_x0.data();
    const double x0 = x0v[0], y0 = x0v[1], z0 = x0v[2], xd0 = x0v[3], yd0 = x0v[4], zd0 = x0v[5];
    const double c = std::cos(n * tau), s = std::sin(n * tau);
    const double nt = n * tau;
    const double x = (4 - 3 * c) * x0 + s / n * xd0 + 2 * (1 - c) / n * yd0;
    const double y = 6 * (s - nt) * x0 + y0 - 2 * (1 - c) / n * xd0 + (4 * s - 3 * nt) / n * yd0;
    const double z = c * z0 + s / n * zd0;
    const double xd = 3 * n * s * x0 + c * xd0 + 2 * s * yd0;
    const double yd = -6 * n * (1 - c) * x0 - 2 * s * xd0 + (4 * c - 3) * yd0;
    const double zd = -n * s * z0 + c * zd0;
    const double xdd = 3 * n * n * x + 2 * n * yd, ydd = -2 * n * xd, zdd = -n * n * z;
    const double hp[3] = {x, y, z};
    const double hv[3] = {xd - n * y, yd + n * x, zd};
    const double ha[3] = {xdd - 2 * n * yd - n * n * x, ydd + 2 * n * xd - n * n * y, zdd};
    const double Rz[9] = {c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0};
    double R[9];
    mm(d_.com_R0.data(), Rz, R);
    mv(R, hp, p);
    mv(R, hv, v);
    mv(R, ha, a);
  }

  // ClientMotionPredictor._attitude: R (row-major), angular velocity and acceleration (world)
  void attitude(double t, double* R, double* w, double* dw) {
    const double tt = std::min(std::max(t - d_.t0, 0.0), d_.horizon);
    const std::vector<double>& ts = d_.ts;
    const long nseg = static_cast<long>(d_.t_old.size());
    long k = segment_;
    if (!(ts[k] < tt && tt <= ts[k + 1])) {  // OdeSolution's rule: bisect_left - 1, clipped
      const long i = static_cast<long>(std::lower_bound(ts.begin(), ts.end(), tt) - ts.begin());
      k = std::min(std::max(i - 1, 0L), nseg - 1);
      segment_ = k;
    }
    const double x = (tt - d_.t_old[k]) / d_.h[k];
    const double x1 = 1 - x;
    const double* c = d_.coef.data() + k * 56;
    double y[7];
    for (int j = 0; j < 7; ++j, c += 8)
      y[j] = ((((((c[0] * x + c[1]) * x1 + c[2]) * x + c[3]) * x1 + c[4]) * x + c[5]) * x1 + c[6]) * x + c[7];
    rotation_from_quat(y[0], y[1], y[2], y[3], R);
    const double* w_b = y + 4;
    double Iw[3], wIw[3], dw_b[3];
    mv(d_.I.data(), w_b, Iw);
    cross(w_b, Iw, wIw);
    mv(d_.neg_I_inv.data(), wIw, dw_b);  // Euler's equations
    mv(R, w_b, w);
    mv(R, dw_b, dw);
  }

  static void quintic_blend(double u, double& s, double& ds, double& dds) {
    if (u <= 0.0) {
      s = ds = dds = 0.0;
    } else if (u >= 1.0) {
      s = 1.0;
      ds = dds = 0.0;
    } else {
      s = std::pow(u, 3.0) * (10 - 15 * u + 6 * u * u);
      ds = 30 * u * u * std::pow(1 - u, 2.0);
      dds = 60 * u * (1 - u) * (1 - 2 * u);
    }
  }

  static void time_warp(double u, double& p, double& dp, double& ddp) {
    if (u <= 0.0) {
      p = dp = ddp = 0.0;
    } else if (u >= 1.0) {
      p = u;
      dp = 1.0;
      ddp = 0.0;
    } else {
      p = std::pow(u, 3.0) * (6 - 8 * u + 3 * u * u);
      dp = u * u * (18 - 32 * u + 15 * u * u);
      ddp = u * (36 - 96 * u + 60 * u * u);
    }
  }

 private:
  ApproachReferenceData d_;
  double t_a2_ = 1, joint_t_a2_ = 1;
  long segment_ = 0;  // used by the last call (calls come in increasing time)

  // ApproachTrajectory._offset_rotation: exp((1 - s) S(phi0)) by Rodrigues' formula
  void offset_rotation(double s, double* Ro) const {
    const double theta = (1 - s) * d_.angle0;
    const double c = std::cos(theta), sn = std::sin(theta);
    const double c1 = 1 - c;
    const double n0 = d_.axis[0], n1 = d_.axis[1], n2 = d_.axis[2];
    const double* o = d_.axis_outer.data();
    Ro[0] = c + c1 * o[0];
    Ro[1] = c1 * o[1] - sn * n2;
    Ro[2] = c1 * o[2] + sn * n1;
    Ro[3] = c1 * o[1] + sn * n2;
    Ro[4] = c + c1 * o[4];
    Ro[5] = c1 * o[5] - sn * n0;
    Ro[6] = c1 * o[2] - sn * n1;
    Ro[7] = c1 * o[5] + sn * n0;
    Ro[8] = c + c1 * o[8];
  }

  // spatial.rotation_tuple_from_quat_xyzw (normalized first)
  static void rotation_from_quat(double x, double y, double z, double w, double* R) {
    const double n = std::sqrt(x * x + y * y + z * z + w * w);
    x = x / n;
    y = y / n;
    z = z / n;
    w = w / n;
    const double tx = 2.0 * x, ty = 2.0 * y, tz = 2.0 * z;
    const double twx = tx * w, twy = ty * w, twz = tz * w;
    const double txx = tx * x, txy = ty * x, txz = tz * x;
    const double tyy = ty * y, tyz = tz * y, tzz = tz * z;
    R[0] = 1.0 - (tyy + tzz);
    R[1] = txy - twz;
    R[2] = txz + twy;
    R[3] = txy + twz;
    R[4] = 1.0 - (txx + tzz);
    R[5] = tyz - twx;
    R[6] = txz - twy;
    R[7] = tyz + twx;
    R[8] = 1.0 - (txx + tyy);
  }

  static void mv(const double* m, const double* x, double* out) {
    out[0] = m[0] * x[0] + m[1] * x[1] + m[2] * x[2];
    out[1] = m[3] * x[0] + m[4] * x[1] + m[5] * x[2];
    out[2] = m[6] * x[0] + m[7] * x[1] + m[8] * x[2];
  }

  static void mm(const double* a, const double* b, double* out) {
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) out[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
  }

  static void cross(const double* a, const double* b, double* out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
  }
};

}  // namespace orbitgrasp
