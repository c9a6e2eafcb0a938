// orbitgrasp._core, the controller core: the compiled path of the unified controller (issue 6).
//
// The same mathematics as the numpy reference path in src/orbitgrasp/control/ (coordinates.py:
// eqs. 7-10, 23; decoupling.py: eqs. 11-14; law.py: eq. 15; model/dynamics.py: eqs. 4, 5, 19;
// qp.py: the problem data of eqs. 19-25), evaluated on preallocated Eigen workspaces. The
// rigid-body terms come from Pinocchio's own algorithms (terms.hpp: the same library the Python
// path calls, linked from the pin wheel's libpinocchio_default), on a copy of the Python model
// made joint by joint (see orbitgrasp/control/compiled.py). The QPs themselves are solved by daqp: from Python in the
// step-by-step path, in C inside the compiled mission loop (qp.hpp, loop.hpp).
//
// Conventions (docs/conventions.md): twists [linear; angular], world axes for the end effector
// (LOCAL_WORLD_ALIGNED), v_s = [v_b (base axes), qdot_n, qdot_r], quaternions (x, y, z, w).
// Everything is SI.

#pragma once

#include <Eigen/Dense>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "integral.hpp"
#include "terms.hpp"

using Eigen::Index;
using Eigen::Matrix3d;
using Eigen::MatrixXd;
using Eigen::Vector3d;
using Eigen::VectorXd;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6X = Eigen::Matrix<double, 6, Eigen::Dynamic>;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <class T>
using CRef = Eigen::Ref<const T>;

namespace orbitgrasp {

inline Matrix3d skew(const Vector3d& w) {
  Matrix3d S;
  S << 0.0, -w(2), w(1), w(2), 0.0, -w(0), -w(1), w(0), 0.0;
  return S;
}

inline MatrixXd sym(const MatrixXd& A) { return 0.5 * (A + A.transpose()); }

// Gains of one phase (PhaseGains of control/unified.py): K_Pe, K_De (6), K_Pn (n), K_Dn (n x n,
// or 0 x 0 for double diagonalization with dd_ratio and dd_scale (n or empty; ignored with a
// given K_Dn)), base_damping (6).
struct Gains {
  Vec6 K_Pe = Vec6::Zero(), K_De = Vec6::Zero(), base_damping = Vec6::Zero();
  VectorXd K_Pn, dd_scale;
  MatrixXd K_Dn;
  double dd_ratio = 0.7;
  bool parallel_posture = false;
};

// The torque QP's fixed data (TorqueRedistributionQP): weights per phase, wheel motor rows and
// limits, optional wheel-speed rows (w_max, horizon h), Tikhonov weight.
struct TorqueQPConfig {
  double Q_tau_b[2] = {1.0, 0.0}, Q_tau_r[2] = {0.0, 1.0};
  VectorXd wheel_torque_max, w_max;
  std::vector<int> wheel_rows;
  bool speed = false;
  double h = 0.2, tikhonov = 1e-9;
};

// ------------------------------------------------------------------------------------------
class Core {
 public:
  Core(int n, int r) : n_(n), r_(r), N_(6 + n + r) {
    if (n < 1 || r < 0) throw std::invalid_argument("need n >= 1 and r >= 0");
    const Index N = N_, m = n + r;
    Ne.setZero(N, m);
    dNe.setZero(N, m);
    Ne.bottomRows(m).setIdentity();
    JN.setZero(N, N);
    JN_inv.setZero(N, N);
    dJN.setZero(N, N);
    Lambda.setZero(N, N);
    Gamma_mu.setZero(N);
    Gamma_T2.setZero(N);
    Gamma_bar.setZero(N);
    Gamma.setZero(N);
    Fp.setZero(N);
  }

  void set_servicer(const std::vector<JointSpec>& joints, int fp, const Matrix3d& fR, const Vector3d& fpos);
  void set_combined(const std::vector<JointSpec>& joints, int fp, const Matrix3d& fR, const Vector3d& fpos);
  void set_client(const std::vector<JointSpec>& joints, int fp, const Matrix3d& fR, const Vector3d& fpos,
                  const Matrix3d& eeR_c, const Vector3d& eep_c);

  // Gains of the approach (post = false) or post-grasp phase; set once.
  void set_gains(bool post, const Vec6& K_Pe, const Vec6& K_De, const VectorXd& K_Pn, const MatrixXd& K_Dn, double dd_ratio, const VectorXd& dd_scale, const Vec6& base_damping, bool parallel_posture);

  // The torque QP's fixed data; set once.
  void set_torque_qp(const Eigen::Vector2d& Q_tau_b, const Eigen::Vector2d& Q_tau_r, const VectorXd& wheel_torque_max, const std::vector<int>& wheel_rows, bool speed, const VectorXd& w_max, double h, double tikhonov);

  // Steps 1-4 of the Algorithm: terms, coordinates (7-10, 23), decoupling (11-14), eq. (15),
  // Gamma_mu and Gamma_T2; post-grasp also eqs. (4), (5), (19) and the force-QP data.
  void nominal(const VectorXd& q, const VectorXd& v, bool post, const Matrix3d& R_d, const Vector3d& p_d, const Vec6& v_d, const Vec6& a_d, const VectorXd& qn_d, const VectorXd& dqn_d, const VectorXd& ddqn_d);

  // Force-QP data (eqs. 19-22) for the end-effector wrench: min 1/2 x'Hx + g'x, l <= C x <= u.
  // model: 0 full, 1 first-order, 2 robust, 3 robust-set (eq. 21 for every client of the set
  // given to set_client_set: rows 6k..6k+5 for client k, eq. 22 last). Returns nothing; read
  // H, g, C, l, u, Bf (6 rows per client: B F_c = C x + Bf).
  void force_problem(const Vec6& F_c_max, int model);

  // robust-set: the clients of the cover (ForceLimitQP "robust-set"; model/uncertainty.py) in
  // the client body frame: masses (K), CoMs (K x 3, offsets from the nominal CoM), inertias about
  // their CoMs (3K x 3, stacked); the limit of their rows is F_c,max (1 - margin) when K > 1.
  void set_client_set(const VectorXd& masses, const MatrixXd& coms, const MatrixXd& inertias, double margin);
  int set_size() const { return static_cast<int>(set_m_.size()); }

  // ForceLimitQP.solve_problem's "active": a row of B F_c = C x + Bf at its limit (1e-6 relative).
  bool force_active(const Vec6& x, const Vec6& F_c_max) const;

  // eq. (19) for every client of the set at the current state (constraint_wrench_maps, its
  // closed form): S_set (6K x 6, S_k stacked), f_set (6K), world axes about the end effector.
  void set_maps();

  // robust-set without the stacked maps (docs/theory.md, "Robust force limit", cost): the same
  // closed form grouped by the clients' CoM and mass, in end-effector axes. set_prepare: the
  // step's shared data (after nominal(), post-grasp) and the QP's H, g and eq. (22) row (as
  // force_problem(F_c_max, 3)); set_values: B F_c,k at x (6K, every client; x = F'_e, world
  // axes); set_rows: client k's rows B S_k (6 x 6, row-major) and B f_k (6).
  void set_prepare(const Vec6& F_c_max);
  void set_values(const double* x, double* out) const;
  void set_rows(Index k, double* BS, double* Bf6) const;
  // one row of client k: c (6) the row r of B S_k, and B f_k (6) unless Bf6 is null
  void set_row(Index k, int r, double* c, double* Bf6) const;
  double set_limit_scale() const { return lim_scale_; }

  // Torque-QP data (eqs. 23-25) given the end-effector wrench F_e* of step 7 and the thruster
  // torque limits (they may change at run time: a failed thruster).
  void torque_problem(const Vec6& F_e, const Eigen::Vector3d& tau_b_max);

  // Step 9: Gamma of eq. (16) with F_r*; post-grasp also the eq. (5) interface-wrench estimate.
  void finish(const VectorXd& F_r);

  // The rigid-body terms alone (what nominal() evaluates first): for benchmarks of the floor.
  void dynamics(const VectorXd& q, const VectorXd& v, bool post);

  // info scalars
  double manipulability() const;
  // spatial.rotation_angle of R_d R^T: atan2(sin, cos), precise near 0 (unlike acos of the trace)
  double orientation_error(const Matrix3d& R_d) const;

  // outputs (read-only views)
  int n_, r_, N_;
  Terms ts_, tsc_, tc_;
  MatrixXd Ne, dNe, JN, JN_inv, dJN, Lambda, Lambda_n, K_Dn;
  VectorXd Gamma_mu, Gamma_T2, Gamma_bar, Gamma, Fp, F_mu, v_N, a_T, v_T, q_err, dq_err;
  Vec6 dx_e, v_e, dv_e, stiff_e, F_e_nom, F_c_est = Vec6::Zero();
  VectorXd Bf;  // B f_k of each map (6 per client)
  Mat6 E;
  Mat6 S_ = Mat6::Zero();
  Vec6 f_ = Vec6::Zero();
  MatrixXd S_set;  // robust-set: S_k stacked (6K x 6), world axes
  VectorXd f_set;  // and f_k (6K)
  RowMat fH, fC, tH, tC;  // QP data: row-major, so numpy gets C-ordered buffers (daqp's layout)
  MatrixXd Bt, tV;
  VectorXd fg, fl, fu, tg, tl, tu;
  VectorXd qc, vc;
  MatrixXd mu_blocks;  // mu_bar of eq. (12)
  TaskIntegral integral;  // T1's integral term (integral.hpp; set_integral, reset_integral)

 private:
  bool post_ = false, has_post_ = false;
  Gains gains_[2];
  TorqueQPConfig tqp_;
  VectorXd v_;
  Matrix3d ee_R_client_ = Matrix3d::Identity();  // the client frame in the end effector's
  Vector3d ee_p_client_ = Vector3d::Zero();
  Eigen::PartialPivLU<MatrixXd> Mlu_;   // of the phase's M
  Eigen::PartialPivLU<MatrixXd> Mslu_;  // of the servicer-only M_s (post-grasp, eq. 5)
  Eigen::PartialPivLU<Mat6> Mclu_;
  Eigen::PartialPivLU<Mat6> AMAlu_;  // of A M^-1 A^T = Lambda_ee^-1 + Lambda_cc^-1 (eqs. 5, 19)
  MatrixXd G_inv_;  // mu_bar stored as the block diagonal of mu
  Mat6 Jb_inv_;
  MatrixXd N_top_;
  MatrixXd Lambda_e_;
  Mat6 Lee_inv_ = Mat6::Zero();  // J_e M_s^-1 J_e^T (force_map)
  VectorXd Gamma_other_;         // Gamma_mu + Gamma_T2 + Jbar_r^T F'_r (force_map)
  VectorXd set_m_;               // robust-set clients: masses, CoM offsets, inertias (client axes)
  std::vector<Vector3d> set_c_;
  std::vector<Matrix3d> set_I_;
  double set_margin_ = 0.0;
  double lim_scale_ = 1.0;  // of the last force_problem's rows
  // set_prepare's data: per client (end-effector axes): lever r (ee origin to the CoM), inertia
  // about the CoM, its CoM group and (CoM, mass) group; per CoM group the blocks of
  // X^-T Lambda_ee X^-1; per (CoM, mass) group G = (Lambda_11 + m I)^-1 and K = G B_c; per
  // client the inverse Schur complement
  bool set_dirty_ = true;
  std::vector<int> set_grp_, set_sub_;   // client -> CoM group, client -> (CoM, mass) group
  std::vector<int> sub_grp_;             // (CoM, mass) group -> CoM group
  std::vector<double> sub_m_;
  std::vector<Vector3d> grp_r_, grp_ac_;
  std::vector<Matrix3d> set_Ie_, grp_B_, grp_C_, sub_G_, sub_K_, set_Si_;
  std::vector<Vector3d> set_q_;
  Matrix3d set_R_ = Matrix3d::Identity();
  Vec6 set_u0_ = Vec6::Zero();
  Mat6 set_Lam_ = Mat6::Zero();
  void set_groups();
  void set_step();
  void set_client_eval(Index k, const Vector3d& u1, const Vector3d& u2g, const Vector3d& Gz1, const Vector3d& KTz1,
                       bool bias, double* out) const;

  void check_nv(const std::vector<JointSpec>& joints, int fp, const Matrix3d& fR, const Vector3d& fpos, Terms& t);

  // eqs. (7)-(10), (23) with their analytic time derivatives: coordinates.projected_coordinates.
  void coordinates(const Terms& t);

  // eqs. (11), (12): mu is never formed in full. With J_N^-T M J_N^-1 = Lambda,
  // mu = J_N^-T C J_N^-1 - Lambda dJ_N/dt J_N^-1, so its diagonal blocks are
  // mu_kk = X_k^T C X_k - Lambda_kk dJ_N,k X_k (X_k: the block's columns of J_N^-1), and
  // mu v_N = J_N^-T C v - Lambda dJ_N/dt v (because J_N^-1 v_N = v).
  void decoupling(const Terms& t, const VectorXd& v);

  // eq. (14) on vectors: P x = J_N J_T^-1 x and dP/dt x = dJ_N J_T^-1 x + J_N d(J_T^-1)/dt x,
  // with J_T^-1 = [[J_b^-1, N_top, 0], [0, I, 0], [0, 0, I]] and
  // d(J_T^-1)/dt = -J_T^-1 dJ_T J_T^-1 = -[[J_b^-1 dJ_e J_T^-1], [0]].
  VectorXd JT_inv_times(const VectorXd& x) const;
  VectorXd P_times(const VectorXd& x) const;
  VectorXd dP_times(const VectorXd& x, const Terms& t) const;

  // eq. (15)'s double-diagonalization damping (law.double_diagonalization_damping).
  static MatrixXd double_diagonalization(const MatrixXd& Lam, const VectorXd& Kp, double zeta);

  // eq. (4) and client terms, then eq. (19)'s map F_c = S F'_e + f (dynamics.constraint_wrench_map).
  void force_map();

  // eq. (4): the client's state rigidly attached to the end effector (v_c = J_c^-1 J_e v_s,
  // dynamics.client_state_from_ee), and its terms.
  void client_terms();

  // eq. (5) with the servicer-only and client terms (dynamics.constraint_wrench); needs the
  // factorizations of force_map() at this state.
  Vec6 constraint_wrench(const VectorXd& G);
};

}  // namespace orbitgrasp
