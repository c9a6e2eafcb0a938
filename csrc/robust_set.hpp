// orbitgrasp._core: the robust-set force QP (eqs. 21', 22; docs/theory.md "Robust force limit")
// by constraint generation on rows computed client by client: WorkingSetQP::solve_rows with the
// rows of Core::set_values (every client's B F_c at a point: the all-rows check) and
// Core::set_row (one row of one client: only for the rows that join the working set); the first
// working set from the previous step's solution (WorkingSetQP::solve_rows, from_previous). The same problem as Core::force_problem(F_c_max, 3) with WorkingSetQP::solve, so the
// same optimum, without forming the 6K x 6 rows of every client at every step.

#pragma once

#ifdef ORBITGRASP_WITH_DAQP

#include <vector>

#include "core.hpp"
#include "qp.hpp"

namespace orbitgrasp {

struct SetRows {
  Core& c;
  Vec6 lim;  // the cover's limit (1 - margin) F_c,max
  double e22;  // eq. (22)'s bound v_e . E K_Pe dx_e
  int K;
  std::vector<int> slot;  // client k's B f_k (computed this step) in fk[slot[k]], or -1
  std::vector<Vec6> fk;

  SetRows(Core& core, const Vec6& F_c_max)
      : c(core), lim(core.set_limit_scale() * F_c_max), e22(core.v_e.dot(core.stiff_e)), K(core.set_size()),
        slot(K, -1) {}

  void values(const double* x, VectorXd& s) {
    c.set_values(x, s.data());
    s(6 * K) = c.v_e.dot(Eigen::Map<const Vec6>(x));
  }
  double lo(int i) const { return i < 6 * K ? -lim(i % 6) : -1e20; }
  double hi(int i) const { return i < 6 * K ? lim(i % 6) : e22; }
  void row(int i, double* cr, double* l, double* u) {
    if (i == 6 * K) {  // eq. (22)
      for (int j = 0; j < 6; ++j) cr[j] = c.v_e(j);
      *l = -1e20;
      *u = e22;
      return;
    }
    const int k = i / 6, r = i % 6;
    const bool first = slot[k] < 0;
    if (first) {
      slot[k] = static_cast<int>(fk.size());
      fk.emplace_back();
    }
    Vec6& f = fk[slot[k]];
    c.set_row(k, r, cr, first ? f.data() : nullptr);
    *l = -lim(r) - f(r);
    *u = lim(r) - f(r);
  }
  bool full(const QPMat** C, const VectorXd** l, const VectorXd** u) {
    c.force_problem(lim / c.set_limit_scale(), 3);  // (the stacked rows: Core::set_maps)
    *C = &c.fC;
    *l = &c.fl;
    *u = &c.fu;
    return true;
  }
};

// F'_e of the robust-set force QP into x (qp: nc = 6K + 1; x_prev: its warm start, updated on
// success). Returns ok; *active: a client's row at its limit (1e-6 relative), as
// ForceLimitQP.solve_problem says it.
inline bool robust_set_solve(Core& c, WorkingSetQP& qp, const Vec6& F_c_max, double* x_prev, Vec6* x, bool* active) {
  c.set_prepare(F_c_max);
  SetRows rows(c, F_c_max);
  if (qp.nc() != 6 * rows.K + 1 || qp.nx() != 6) throw std::invalid_argument("robust_set_solve: WorkingSetQP(6, 6K + 1)");
  *active = false;
  if (!qp.solve_rows(c.fH, c.fg, rows, x_prev, true)) return false;
  *x = qp.x();
  const VectorXd& s = qp.values();
  for (int i = 0; i < 6 * rows.K; ++i)
    if (std::abs(s(i)) >= rows.lim(i % 6) * (1 - 1e-6)) *active = true;
  return true;
}

}  // namespace orbitgrasp

#endif  // ORBITGRASP_WITH_DAQP
