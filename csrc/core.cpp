// orbitgrasp._core: the controller core's equations (declared in core.hpp), in their own
// translation unit: Eigen only (no Pinocchio, no pybind11), so that it compiles in parallel with
// the bindings and the loop.

#include "core.hpp"

namespace orbitgrasp {

void Core::set_servicer(const std::vector<JointSpec>& joints, int fp, const Matrix3d& fR, const Vector3d& fpos) {
  check_nv(joints, fp, fR, fpos, ts_);
}

void Core::set_combined(const std::vector<JointSpec>& joints, int fp, const Matrix3d& fR, const Vector3d& fpos) {
  check_nv(joints, fp, fR, fpos, tsc_);
  has_post_ = true;
}

void Core::set_client(const std::vector<JointSpec>& joints, int fp, const Matrix3d& fR, const Vector3d& fpos, const Matrix3d& eeR_c, const Vector3d& eep_c) {
  tc_.build(joints, fp, fR, fpos);
  if (tc_.nv() != 6) throw std::invalid_argument("the client model must be one free body (nv = 6)");
  ee_R_client_ = eeR_c;
  set_dirty_ = true;
  ee_p_client_ = eep_c;
}

void Core::set_gains(bool post, const Vec6& K_Pe, const Vec6& K_De, const VectorXd& K_Pn, const MatrixXd& K_Dn, double dd_ratio, const VectorXd& dd_scale, const Vec6& base_damping, bool parallel_posture) {
  if (K_Pn.size() != n_ || (K_Dn.size() && (K_Dn.rows() != n_ || K_Dn.cols() != n_)) ||
      (!K_Dn.size() && dd_scale.size() && dd_scale.size() != n_))
    throw std::invalid_argument("gains: K_Pn, K_Dn or dd_scale do not match the n joints");
  gains_[post] = Gains{K_Pe, K_De, base_damping, K_Pn, dd_scale, K_Dn, dd_ratio, parallel_posture};
}

void Core::set_torque_qp(const Eigen::Vector2d& Q_tau_b, const Eigen::Vector2d& Q_tau_r, const VectorXd& wheel_torque_max, const std::vector<int>& wheel_rows, bool speed, const VectorXd& w_max, double h, double tikhonov) {
  if (wheel_torque_max.size() != r_ || w_max.size() != r_) throw std::invalid_argument("wheel limits: expected r values");
  for (int j : wheel_rows)
    if (j < 0 || j >= r_) throw std::invalid_argument("wheel row out of range");
  tqp_ = TorqueQPConfig{{Q_tau_b(0), Q_tau_b(1)}, {Q_tau_r(0), Q_tau_r(1)}, wheel_torque_max, w_max, wheel_rows,
                        speed, h, tikhonov};
}

void Core::nominal(const VectorXd& q, const VectorXd& v, bool post, const Matrix3d& R_d, const Vector3d& p_d, const Vec6& v_d, const Vec6& a_d, const VectorXd& qn_d, const VectorXd& dqn_d, const VectorXd& ddqn_d) {
  const Index n = n_, r = r_, N = N_;
  const Gains& gn = gains_[post];
  if (gn.K_Pn.size() != n) throw std::logic_error("gains not set (set_gains)");
  const Vec6& K_Pe = gn.K_Pe;
  const Vec6& K_De = gn.K_De;
  const VectorXd& K_Pn = gn.K_Pn;
  if (q.size() != 7 + n + r || v.size() != N) throw std::invalid_argument("q or v has the wrong size");
  if (post && !has_post_) throw std::logic_error("post-grasp models not set");
  post_ = post;
  v_ = v;
  ts_.evaluate(q, v);
  if (post) tsc_.evaluate(q, v);
  const Terms& t = post ? tsc_ : ts_;
  coordinates(t);
  decoupling(t, v);

  // eq. (15): pose error with E, feedback, feedforward.
  Matrix3d Rerr = R_d * t.R.transpose();
  Eigen::Quaterniond qe(Rerr);
  Eigen::Vector4d c = qe.coeffs();  // x y z w
  if (c(3) < 0) c = -c;
  const double eta = c(3);
  const Vector3d eps = c.head<3>();
  dx_e << p_d - t.p, eps;
  E.setIdentity();
  E.bottomRightCorner<3, 3>() = eta * Matrix3d::Identity() + skew(eps);
  v_e = t.J * v;
  dv_e = v_d - v_e;
  q_err = qn_d - q.segment(7, n);
  dq_err = dqn_d - v.segment(6, n);
  K_Dn = gn.K_Dn;
  if (gn.K_Dn.size() == 0) {
    K_Dn = double_diagonalization(Lambda_n, K_Pn, gn.dd_ratio);
    if (gn.dd_scale.size() == n) {
      VectorXd s = gn.dd_scale.cwiseSqrt();
      K_Dn = s.asDiagonal() * K_Dn * s.asDiagonal();
    }
  }
  a_T.setZero(N);
  v_T.setZero(N);
  a_T << a_d, ddqn_d, VectorXd::Zero(r);
  v_T << v_d, dqn_d, VectorXd::Zero(r);
  stiff_e = E * K_Pe.cwiseProduct(dx_e);
  // Lambda' a_T + mu' v_T with Lambda' = Lambda P, mu' = mu_bar P + Lambda dP/dt (eq. 14)
  Fp = Lambda * (P_times(a_T) + dP_times(v_T, t)) + mu_blocks * P_times(v_T);
  Fp.head<6>() += stiff_e + K_De.cwiseProduct(dv_e);
  integral.add(post, dx_e, Fp.head<6>());  // eq. (15)'s integral term, if any (integral.hpp)
  Fp.segment(6, n) += K_Pn.cwiseProduct(q_err) + K_Dn * dq_err;
  F_e_nom = Fp.head<6>();

  Gamma_mu = JN.transpose() * F_mu;
  if (gn.parallel_posture && post) {
    Gamma_T2.setZero();
    Gamma_T2.segment(6, n) = K_Pn.cwiseProduct(q_err) + K_Dn * dq_err;
  } else {
    Gamma_T2 = JN.middleRows(6, n).transpose() * Fp.segment(6, n);
  }
  if ((gn.base_damping.array() > 0).any()) {  // base-twist damping in the nullspace of T1
    VectorXd g = VectorXd::Zero(N);
    g.head<6>() = -gn.base_damping.cwiseProduct(v.head<6>());
    Gamma_T2 += g - t.J.transpose() * (JN_inv.leftCols(6).transpose() * g);
  }
  if (post) force_map();
}

void Core::force_problem(const Vec6& F_c_max, int model) {
  if (model < 0 || model > 3) throw std::invalid_argument("force model: 0 full, 1 first-order, 2 robust, 3 robust-set");
  if (model == 3 && set_m_.size() == 0) throw std::logic_error("robust-set: no client set (set_client_set)");
  const Matrix3d Rt = tsc_.R.transpose();
  const Index K = model == 3 ? set_m_.size() : 1;
  const Index nf = 6 * K;
  const Index nc = nf + 1 + (model == 2 ? 6 : 0);
  fC.setZero(nc, 6);
  fl.setZero(nc);
  fu.setZero(nc);
  Bf.setZero(nf);
  if (model == 3) set_maps();
  for (Index k = 0; k < K; ++k) {  // rows B S_k, B f_k with B = diag(R^T, R^T)
    Mat6 S = model == 1 ? Mat6(-Mat6::Identity()) : model == 3 ? Mat6(S_set.middleRows<6>(6 * k)) : S_;
    Vec6 f = model == 1 ? Vec6::Zero() : model == 3 ? Vec6(f_set.segment<6>(6 * k)) : f_;
    fC.block<3, 6>(6 * k, 0) = Rt * S.topRows<3>();
    fC.block<3, 6>(6 * k + 3, 0) = Rt * S.bottomRows<3>();
    Bf.segment<3>(6 * k) = Rt * f.head<3>();
    Bf.segment<3>(6 * k + 3) = Rt * f.tail<3>();
  }
  lim_scale_ = K > 1 ? 1.0 - set_margin_ : 1.0;
  const Vec6 lim = lim_scale_ * F_c_max;
  for (Index k = 0; k < K; ++k) {
    fl.segment<6>(6 * k) = -lim - Bf.segment<6>(6 * k);
    fu.segment<6>(6 * k) = lim - Bf.segment<6>(6 * k);
  }
  fC.row(nf) = v_e.transpose();
  fl(nf) = -1e20;
  fu(nf) = v_e.dot(stiff_e);
  if (model == 2) {
    fC.block<3, 3>(nf + 1, 0) = -Rt;
    fC.block<3, 3>(nf + 4, 3) = -Rt;
    fl.tail(6) = -F_c_max;
    fu.tail(6) = F_c_max;
  }
  fH = F_c_max.array().square().inverse().matrix().asDiagonal();
  fg = -(fH * F_e_nom);
}

void Core::set_client_set(const VectorXd& masses, const MatrixXd& coms, const MatrixXd& inertias, double margin) {
  const Index K = masses.size();
  if (coms.rows() != K || coms.cols() != 3 || inertias.rows() != 3 * K || inertias.cols() != 3)
    throw std::invalid_argument("client set: masses (K), coms (K x 3), inertias (3K x 3)");
  if (!(margin >= 0.0 && margin < 1.0)) throw std::invalid_argument("client set: margin must be in [0, 1)");
  set_m_ = masses;
  set_c_.assign(K, Vector3d::Zero());
  set_I_.assign(K, Matrix3d::Zero());
  for (Index k = 0; k < K; ++k) {
    set_c_[k] = coms.row(k).transpose();
    set_I_[k] = inertias.middleRows<3>(3 * k);
  }
  set_margin_ = margin;
  set_dirty_ = true;
  S_set.setZero(6 * K, 6);
  f_set.setZero(6 * K);
}

bool Core::force_active(const Vec6& x, const Vec6& F_c_max) const {
  const Index K = Bf.size() / 6;
  const VectorXd Fc = fC.topRows(6 * K) * x + Bf;
  for (Index i = 0; i < 6 * K; ++i)
    if (std::abs(Fc(i)) >= lim_scale_ * F_c_max(i % 6) * (1 - 1e-6)) return true;
  return false;
}

// The robust set's maps of eq. (19), grouped (docs/theory.md, "Robust force limit", cost). In
// end-effector axes (B = diag(R^T, R^T)), about the end-effector origin, client k (mass m, lever
// r to its CoM, inertia I about its CoM) has the spatial inertia M = X^T D X with
// X = [I, -[r]x; 0, I], D = diag(m I, I), and velocity-product wrench h = X^T h^, h^ =
// (m w x (w x r), w x (I w)). With Lambda = L^-1 (L = J_e M_s^-1 J_e^T) and u = B F'_e +
// Lambda B a_s, dynamics.constraint_wrench_maps' F_c = -(L + M^-1)^-1 (L F'_e + a_s + M^-1 h)
// is B F_c = -(M a + h) with (M + Lambda) a = u - h, i.e.
//   B F_c = -X^T (D b + h^),   (X^-T Lambda X^-1 + D) b = X^-T u - h^   (b = X a).
// X^-T Lambda X^-1 = [[A, B_c], [B_c^T, C]] has A = Lambda_11 for every client, B_c and C per
// CoM; the 6 x 6 system is solved by its Schur complement: G = (A + m I)^-1 and K = G B_c per
// (CoM, mass), S = C - B_c^T K + I per client (3 x 3), b_2 = S^-1 (z_2 - K^T z_1),
// b_1 = G z_1 - K b_2.
void Core::set_groups() {
  const Index K = set_m_.size();
  set_grp_.assign(K, 0);
  set_sub_.assign(K, 0);
  sub_grp_.clear();
  sub_m_.clear();
  grp_r_.clear();
  set_Ie_.assign(K, Matrix3d::Zero());
  std::vector<Vector3d> coms;
  for (Index k = 0; k < K; ++k) {
    int g = -1;
    for (int j = 0; j < static_cast<int>(coms.size()); ++j)
      if (coms[j] == set_c_[k]) g = j;
    if (g < 0) {
      g = static_cast<int>(coms.size());
      coms.push_back(set_c_[k]);
      grp_r_.push_back(ee_p_client_ + ee_R_client_ * set_c_[k]);
    }
    int sg = -1;
    for (int j = 0; j < static_cast<int>(sub_m_.size()); ++j)
      if (sub_grp_[j] == g && sub_m_[j] == set_m_(k)) sg = j;
    if (sg < 0) {
      sg = static_cast<int>(sub_m_.size());
      sub_grp_.push_back(g);
      sub_m_.push_back(set_m_(k));
    }
    set_grp_[k] = g;
    set_sub_[k] = sg;
    set_Ie_[k] = ee_R_client_ * set_I_[k] * ee_R_client_.transpose();
  }
  const size_t ng = grp_r_.size(), ns = sub_m_.size();
  grp_ac_.assign(ng, Vector3d::Zero());
  grp_B_.assign(ng, Matrix3d::Zero());
  grp_C_.assign(ng, Matrix3d::Zero());
  sub_G_.assign(ns, Matrix3d::Zero());
  sub_K_.assign(ns, Matrix3d::Zero());
  set_Si_.assign(K, Matrix3d::Zero());
  set_q_.assign(K, Vector3d::Zero());
  set_dirty_ = false;
}

void Core::set_step() {
  if (set_dirty_) set_groups();
  const Index K = set_m_.size();
  const Matrix3d R = ts_.R;
  const Matrix3d Rt = R.transpose();
  set_R_ = R;
  Mat6 Le;  // B L B^T
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 2; ++j) Le.block<3, 3>(3 * i, 3 * j) = Rt * Lee_inv_.block<3, 3>(3 * i, 3 * j) * R;
  Le = 0.5 * (Le + Le.transpose());
  set_Lam_ = Le.llt().solve(Mat6::Identity());
  const Vec6 a_s = ts_.J * Mslu_.solve(Gamma_other_ - ts_.C * v_) + ts_.dJ * v_;
  Vec6 ae;
  ae << Rt * a_s.head<3>(), Rt * a_s.tail<3>();
  set_u0_ = set_Lam_ * ae;
  const Vector3d w = Rt * (ts_.J.bottomRows<3>() * v_);
  const Matrix3d L11 = set_Lam_.topLeftCorner<3, 3>(), L12 = set_Lam_.topRightCorner<3, 3>(),
                 L21 = set_Lam_.bottomLeftCorner<3, 3>(), L22 = set_Lam_.bottomRightCorner<3, 3>();
  for (size_t g = 0; g < grp_r_.size(); ++g) {
    const Matrix3d S = skew(grp_r_[g]);
    const Matrix3d Bc = L11 * S + L12;
    grp_B_[g] = Bc;
    grp_C_[g] = L22 + L21 * S - S * Bc;
    grp_ac_[g] = w.cross(w.cross(grp_r_[g]));
  }
  for (size_t j = 0; j < sub_m_.size(); ++j) {
    Matrix3d A = L11;
    A.diagonal().array() += sub_m_[j];
    sub_G_[j] = A.inverse();
    sub_K_[j] = sub_G_[j] * grp_B_[sub_grp_[j]];
  }
  for (Index k = 0; k < K; ++k) {
    const int g = set_grp_[k], j = set_sub_[k];
    Matrix3d Sc = grp_C_[g] - grp_B_[g].transpose() * sub_K_[j] + set_Ie_[k];
    set_Si_[k] = (0.5 * (Sc + Sc.transpose())).inverse();
    set_q_[k] = w.cross(set_Ie_[k] * w);
  }
}

// client k's B F_c (bias: with u0 and h^) given u's parts per CoM group: u1, u2g = u_2 - r x u_1;
// per (CoM, mass) group: G z_1, K^T z_1
void Core::set_client_eval(Index k, const Vector3d& u1, const Vector3d& u2g, const Vector3d& Gz1, const Vector3d& KTz1,
                           bool bias, double* out) const {
  (void)u1;
  const int g = set_grp_[k], j = set_sub_[k];
  const double m = set_m_(k);
  Vector3d t = u2g - KTz1;
  if (bias) t -= set_q_[k];
  const Vector3d b2 = set_Si_[k] * t;
  const Vector3d b1 = Gz1 - sub_K_[j] * b2;
  Vector3d g1 = m * b1, g2 = set_Ie_[k] * b2;
  if (bias) {
    g1 += m * grp_ac_[g];
    g2 += set_q_[k];
  }
  const Vector3d top = -g1, bot = -(grp_r_[g].cross(g1) + g2);
  for (int i = 0; i < 3; ++i) {
    out[i] = top(i);
    out[3 + i] = bot(i);
  }
}

void Core::set_values(const double* x, double* out) const {
  const Index K = set_m_.size();
  const Eigen::Map<const Vec6> X(x);
  Vec6 u;
  u << set_R_.transpose() * X.head<3>(), set_R_.transpose() * X.tail<3>();
  u += set_u0_;
  const Vector3d u1 = u.head<3>(), u2 = u.tail<3>();
  const size_t ng = grp_r_.size(), ns = sub_m_.size();
  std::vector<Vector3d> u2g(ng), Gz1(ns), KTz1(ns);
  for (size_t g = 0; g < ng; ++g) u2g[g] = u2 - grp_r_[g].cross(u1);
  for (size_t j = 0; j < ns; ++j) {
    const Vector3d z1 = u1 - sub_m_[j] * grp_ac_[sub_grp_[j]];
    Gz1[j] = sub_G_[j] * z1;
    KTz1[j] = sub_K_[j].transpose() * z1;
  }
  for (Index k = 0; k < K; ++k) {
    const int g = set_grp_[k], j = set_sub_[k];
    set_client_eval(k, u1, u2g[g], Gz1[j], KTz1[j], true, out + 6 * k);
  }
}

void Core::set_rows(Index k, double* BS, double* Bf6) const {
  // B f_k: the value at F'_e = 0; B S_k = S^e B with S^e's columns the linear part at unit u
  const int g = set_grp_[k], j = set_sub_[k];
  const double m = sub_m_[j];
  {
    const Vector3d u1 = set_u0_.head<3>(), u2 = set_u0_.tail<3>();
    const Vector3d z1 = u1 - m * grp_ac_[g];
    set_client_eval(k, u1, u2 - grp_r_[g].cross(u1), sub_G_[j] * z1, sub_K_[j].transpose() * z1, true, Bf6);
  }
  Mat6 Se;
  for (int c = 0; c < 6; ++c) {
    Vec6 e = Vec6::Zero();
    e(c) = 1.0;
    const Vector3d u1 = e.head<3>(), u2 = e.tail<3>();
    set_client_eval(k, u1, u2 - grp_r_[g].cross(u1), sub_G_[j] * u1, sub_K_[j].transpose() * u1, false, Se.col(c).data());
  }
  Eigen::Map<Eigen::Matrix<double, 6, 6, Eigen::RowMajor>> C(BS);
  const Matrix3d Rt = set_R_.transpose();
  for (int i = 0; i < 2; ++i)
    for (int jj = 0; jj < 2; ++jj) C.block<3, 3>(3 * i, 3 * jj) = Se.block<3, 3>(3 * i, 3 * jj) * Rt;
}

void Core::set_row(Index k, int r, double* c, double* Bf6) const {
  // row r of S^e = -X^T D P^-1 X^-T (P = X^-T Lambda X^-1 + D symmetric) is -(X^-1 P^-1 D X e_r)^T
  const int g = set_grp_[k], j = set_sub_[k];
  const double m = set_m_(k);
  const Vector3d& rg = grp_r_[g];
  if (Bf6) {
    const Vector3d u1 = set_u0_.head<3>(), u2 = set_u0_.tail<3>();
    const Vector3d z1 = u1 - m * grp_ac_[g];
    set_client_eval(k, u1, u2 - rg.cross(u1), sub_G_[j] * z1, sub_K_[j].transpose() * z1, true, Bf6);
  }
  Vector3d a1 = Vector3d::Zero(), a2 = Vector3d::Zero();  // X e_r = (e_1 - r x e_2, e_2)
  if (r < 3) a1(r) = 1.0;
  else {
    a2(r - 3) = 1.0;
    a1 = -rg.cross(a2);
  }
  const Vector3d z1 = m * a1, z2 = set_Ie_[k] * a2;  // D X e_r
  const Vector3d y2 = set_Si_[k] * (z2 - sub_K_[j].transpose() * z1);
  const Vector3d y1 = sub_G_[j] * z1 - sub_K_[j] * y2;
  const Vector3d c1 = -set_R_ * (y1 + rg.cross(y2)), c2 = -set_R_ * y2;  // (X^-1 y = (y_1 + r x y_2, y_2)), then B
  for (int i = 0; i < 3; ++i) {
    c[i] = c1(i);
    c[3 + i] = c2(i);
  }
}

void Core::set_prepare(const Vec6& F_c_max) {
  if (set_m_.size() == 0) throw std::logic_error("robust-set: no client set (set_client_set)");
  set_step();
  lim_scale_ = set_m_.size() > 1 ? 1.0 - set_margin_ : 1.0;
  fH = F_c_max.array().square().inverse().matrix().asDiagonal();
  fg = -(fH * F_e_nom);
}

void Core::set_maps() {
  // eq. (19) for every client, world axes (dynamics.constraint_wrench_maps), from the grouped
  // form above: S_k = B^T (B S_k), f_k = B^T (B f_k)
  set_step();
  const Index K = set_m_.size();
  const Matrix3d& R = set_R_;
  Eigen::Matrix<double, 6, 6, Eigen::RowMajor> BS;
  Vec6 Bfk;
  for (Index k = 0; k < K; ++k) {
    set_rows(k, BS.data(), Bfk.data());
    S_set.block<3, 6>(6 * k, 0) = R * BS.topRows<3>();
    S_set.block<3, 6>(6 * k + 3, 0) = R * BS.bottomRows<3>();
    f_set.segment<3>(6 * k) = R * Bfk.head<3>();
    f_set.segment<3>(6 * k + 3) = R * Bfk.tail<3>();
  }
}

void Core::torque_problem(const Vec6& F_e, const Eigen::Vector3d& tau_b_max) {
  const Index r = r_;
  const TorqueQPConfig& c = tqp_;
  const double Q_tau_b = c.Q_tau_b[post_], Q_tau_r = c.Q_tau_r[post_], h = c.h;
  const VectorXd& wheel_torque_max = c.wheel_torque_max;
  const VectorXd& w_max = c.w_max;
  const std::vector<int>& wheel_rows = c.wheel_rows;
  const bool speed = c.speed;
  const Terms& t = post_ ? tsc_ : ts_;
  Gamma_bar = t.J.transpose() * F_e + Gamma_T2 + Gamma_mu;
  if (r == 0) return;
  const auto Jbar_r = JN.bottomRows(r);
  // QP in y = V^T F'_r, B_t = U [Sigma 0] V^T, B_t V built exactly (qp.TorqueRedistributionQP.solve)
  MatrixXd Bt_x = Jbar_r.middleCols(3, 3).transpose();  // 3 x r
  Eigen::JacobiSVD<MatrixXd> svd(Bt_x, Eigen::ComputeFullU | Eigen::ComputeFullV);
  tV = svd.matrixV();
  const Index k = svd.singularValues().size();
  Bt.setZero(3, r);
  Bt.leftCols(k) = svd.matrixU().leftCols(k) * svd.singularValues().asDiagonal();
  MatrixXd BwV = Jbar_r.rightCols(r).transpose() * tV;
  Vector3d tb = Gamma_bar.segment<3>(3);
  VectorXd tw = Gamma_bar.tail(r);
  tH = Q_tau_b * Bt.transpose() * Bt + Q_tau_r * BwV.transpose() * BwV;
  tH.diagonal().array() += c.tikhonov * (1.0 + tH.diagonal().maxCoeff());
  tg = Q_tau_b * Bt.transpose() * tb + Q_tau_r * BwV.transpose() * tw;
  const Index nw = static_cast<Index>(wheel_rows.size());
  const Index nc = 3 + nw + (speed ? r : 0);
  tC.setZero(nc, r);
  tl.setZero(nc);
  tu.setZero(nc);
  tC.topRows(3) = Bt;
  tl.head(3) = -tau_b_max - tb;
  tu.head(3) = tau_b_max - tb;
  for (Index j = 0; j < nw; ++j) {
    const int w = wheel_rows[j];
    tC.row(3 + j) = BwV.row(w);
    tl(3 + j) = -wheel_torque_max(w) - tw(w);
    tu(3 + j) = wheel_torque_max(w) - tw(w);
  }
  if (speed) {  // wheel acceleration without F_r: [M^-1 (Gamma_bar - C v)]_r; F_r adds M_rr^-1 F_r
    VectorXd a0 = Mlu_.solve(Gamma_bar - t.C * v_).tail(r);
    VectorXd wr = v_.tail(r);
    tC.bottomRows(r) = Lambda.bottomRightCorner(r, r).inverse() * tV;
    tl.tail(r) = (-w_max - wr) / h - a0;
    tu.tail(r) = (w_max - wr) / h - a0;
  }
}

void Core::finish(const VectorXd& F_r) {
  const Index r = r_;
  Gamma = Gamma_bar;
  if (r) Gamma += JN.bottomRows(r).transpose() * F_r;
  if (post_) {
    Vec6 Fc = constraint_wrench(Gamma);
    const Matrix3d& R = ts_.R;
    F_c_est << R.transpose() * Fc.head<3>(), R.transpose() * Fc.tail<3>();
  }
}

void Core::dynamics(const VectorXd& q, const VectorXd& v, bool post) {
  ts_.evaluate(q, v);
  if (post) {
    tsc_.evaluate(q, v);
    v_ = v;
    client_terms();
  }
}

double Core::manipulability() const {
  const auto Jm = ts_.J.middleCols(6, n_);
  Mat6 A = Jm * Jm.transpose();
  return std::sqrt(std::max(A.determinant(), 0.0));
}

double Core::orientation_error(const Matrix3d& R_d) const {
  Matrix3d A = R_d * ts_.R.transpose();
  const double x = A(2, 1) - A(1, 2), y = A(0, 2) - A(2, 0), z = A(1, 0) - A(0, 1);
  const double s = 0.5 * std::sqrt(x * x + y * y + z * z);
  const double c = 0.5 * (A(0, 0) + A(1, 1) + A(2, 2) - 1.0);
  return std::atan2(s, c);
}

void Core::check_nv(const std::vector<JointSpec>& joints, int fp, const Matrix3d& fR, const Vector3d& fpos, Terms& t) {
  t.build(joints, fp, fR, fpos);
  if (t.nv() != N_) throw std::invalid_argument("model nv does not match 6 + n + r");
}

void Core::coordinates(const Terms& t) {
  const Index n = n_, r = r_, m = n_ + r_;
  const MatrixXd& M = t.M;
  const MatrixXd& Mdot = t.Mdot;
  Jb_inv_ = t.J.leftCols<6>().inverse();
  N_top_ = -Jb_inv_ * t.J.middleCols(6, n);
  const MatrixXd dN_top = -Jb_inv_ * (t.dJ.middleCols(6, n) + t.dJ.leftCols<6>() * N_top_);
  Ne.topLeftCorner(6, n) = N_top_;
  dNe.topLeftCorner(6, n) = dN_top;
  // N_e = [[N_top, 0], [I_n, 0], [0, I_r]] and dN_e = [[dN_top, 0], [0, 0]]: every product
  // with them is a block operation (no N x N x N product below).
  MatrixXd MNe(N_, m);  // M N_e
  MNe.leftCols(n) = M.leftCols(6) * N_top_ + M.middleCols(6, n);
  MNe.rightCols(r) = M.rightCols(r);
  MatrixXd G(m, m);  // N_e^T M N_e
  G.topRows(n) = N_top_.transpose() * MNe.topRows(6) + MNe.middleRows(6, n);
  G.bottomRows(r) = MNe.bottomRows(r);
  G_inv_ = sym(G.inverse());
  const MatrixXd Gn = G_inv_.topRows(n);  // n x m
  JN.middleRows(6, n).noalias() = Gn * MNe.transpose();
  MatrixXd NeT_Mdot(m, N_);  // N_e^T dM/dt
  NeT_Mdot.topRows(n) = N_top_.transpose() * Mdot.topRows(6) + Mdot.middleRows(6, n);
  NeT_Mdot.bottomRows(r) = Mdot.bottomRows(r);
  MatrixXd dG(m, m);  // dN_e^T M N_e + N_e^T dM/dt N_e + N_e^T M dN_e
  dG.leftCols(n) = NeT_Mdot.leftCols(6) * N_top_ + NeT_Mdot.middleCols(6, n);
  dG.rightCols(r) = NeT_Mdot.rightCols(r);
  const MatrixXd dNeT_MNe = dN_top.transpose() * MNe.topRows(6);  // n x m: the nonzero rows
  dG.topRows(n) += dNeT_MNe;
  dG.leftCols(n) += dNeT_MNe.transpose();
  const MatrixXd dG_inv = -G_inv_ * dG * G_inv_;
  MatrixXd W = NeT_Mdot;  // dN_e^T M + N_e^T dM/dt
  W.topRows(n) += dN_top.transpose() * M.topRows(6);
  dJN.middleRows(6, n).noalias() = dG_inv.topRows(n) * MNe.transpose() + Gn * W;
  // eq. (23)
  if (r) {
    Eigen::PartialPivLU<MatrixXd> lu(MatrixXd(M.bottomRightCorner(r, r)));
    JN.bottomRows(r) = lu.solve(M.bottomRows(r));
    dJN.bottomRows(r) = lu.solve(Mdot.bottomRows(r) - Mdot.bottomRightCorner(r, r) * JN.bottomRows(r));
  }
  JN.topRows(6) = t.J;
  dJN.topRows(6) = t.dJ;
  // dynamically consistent inverses (eq. 10), structured form
  Mlu_.compute(M);
  const MatrixXd MinvJeT = Mlu_.solve(t.J.transpose());
  Lambda_e_ = sym(Mat6((t.J * MinvJeT).inverse()));
  Lambda_n = sym(MatrixXd(G_inv_.topLeftCorner(n, n)).inverse());
  JN_inv.leftCols(6) = MinvJeT * Lambda_e_;
  const MatrixXd Z = G_inv_.leftCols(n) * Lambda_n;  // m x n; N_e Z by blocks
  JN_inv.block(0, 6, 6, n) = N_top_ * Z.topRows(n);
  JN_inv.block(6, 6, m, n) = Z;
  JN_inv.rightCols(r) = Ne.rightCols(r);
  Lambda.setZero();
  Lambda.topLeftCorner(6, 6) = Lambda_e_;
  Lambda.block(6, 6, n, n) = Lambda_n;
  if (r) Lambda.bottomRightCorner(r, r) = sym(M.bottomRightCorner(r, r));
}

void Core::decoupling(const Terms& t, const VectorXd& v) {
  const Index n = n_, r = r_, N = N_;
  const MatrixXd CX = t.C * JN_inv;
  mu_blocks.setZero(N, N);
  const Index starts[3] = {0, 6, 6 + n}, sizes[3] = {6, n, r};
  for (int b = 0; b < 3; ++b) {
    const Index s0 = starts[b], k = sizes[b];
    if (!k) continue;
    const auto X = JN_inv.middleCols(s0, k);
    mu_blocks.block(s0, s0, k, k).noalias() =
        X.transpose() * CX.middleCols(s0, k) - Lambda.block(s0, s0, k, k) * (dJN.middleRows(s0, k) * X);
  }
  v_N = JN * v;
  F_mu = JN_inv.transpose() * (t.C * v) - Lambda * (dJN * v) - mu_blocks * v_N;
}

VectorXd Core::JT_inv_times(const VectorXd& x) const {
  VectorXd y = x;
  y.head<6>() = Jb_inv_ * x.head<6>() + N_top_ * x.segment(6, n_);
  return y;
}

VectorXd Core::P_times(const VectorXd& x) const { return JN * JT_inv_times(x); }

VectorXd Core::dP_times(const VectorXd& x, const Terms& t) const {
  const VectorXd y = JT_inv_times(x);
  return dJN * y - JN.leftCols(6) * (Jb_inv_ * (t.dJ * y));
}

MatrixXd Core::double_diagonalization(const MatrixXd& Lam, const VectorXd& Kp, double zeta) {
  MatrixXd K = Kp.asDiagonal();
  Eigen::GeneralizedSelfAdjointEigenSolver<MatrixXd> es(K, Lam);
  VectorXd d0 = (2.0 * zeta) * es.eigenvalues().cwiseMax(0.0).cwiseSqrt();
  MatrixXd B = Lam * es.eigenvectors();
  return B * d0.asDiagonal() * B.transpose();
}

void Core::force_map() {
  const Index r = r_;
  client_terms();
  Mslu_.compute(ts_.M);
  Mclu_.compute(Mat6(tc_.M));
  Lee_inv_ = ts_.J * Mslu_.solve(ts_.J.transpose());
  const Mat6 Lcc_inv = tc_.J * Mclu_.solve(Mat6(tc_.J.transpose()));
  AMAlu_.compute(Lee_inv_ + Lcc_inv);  // A M^-1 A^T of eq. (5), used again by constraint_wrench
  S_ = -AMAlu_.solve(Lee_inv_);
  Gamma_other_ = Gamma_mu + Gamma_T2;
  if (r) Gamma_other_ += JN.bottomRows(r).transpose() * Fp.tail(r);
  f_ = constraint_wrench(Gamma_other_);
}

void Core::client_terms() {
  const Matrix3d Rc = ts_.R * ee_R_client_;  // world_T_client = world_T_ee * ee_T_client
  const Vector3d pc = ts_.p + ts_.R * ee_p_client_;
  const Vector3d rr = pc - ts_.p;
  const Vec6 ve = ts_.J * v_;
  const Vector3d w = ve.tail<3>();
  Eigen::Quaterniond quat(Rc);
  qc.resize(7);
  qc << pc, quat.coeffs();
  vc.resize(6);
  vc << Rc.transpose() * (ve.head<3>() + w.cross(rr)), Rc.transpose() * w;
  tc_.evaluate(qc, vc);
}

Vec6 Core::constraint_wrench(const VectorXd& G) {
  VectorXd b_s = Mslu_.solve(G - ts_.C * v_);
  Vec6 b_c = Mclu_.solve(Vec6(-(tc_.C * vc)));
  Vec6 rhs = -(ts_.J * b_s) + tc_.J * b_c - ts_.dJ * v_ + tc_.dJ * vc;
  return AMAlu_.solve(rhs);
}

}  // namespace orbitgrasp
