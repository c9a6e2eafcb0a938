// orbitgrasp._core, the QP solver of the compiled mission loop: daqp's C library (compiled from
// daqp's own sources by setup.py), called exactly as daqp's Python module calls it for
// ``daqp.solve(H, g, C, u, l, sense, primal_start=x_prev)`` in orbitgrasp.control.qp.DenseQP:
// active set initialized from the previous solution, a one-shot workspace, the primal start
// injected, solve. Same sequence, same settings, same data: both paths return the same x.

#pragma once

#ifdef ORBITGRASP_WITH_DAQP

#include <Eigen/Dense>
#include <cmath>
#include <cstdlib>
#include <algorithm>
#include <utility>
#include <vector>

extern "C" {
#include "api.h"
}

namespace orbitgrasp {

using QPMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// One daqp solve of min 1/2 x'Hx + g'x, l <= C x <= u (nc rows of the row-major C), exactly as
// daqp.solve does it: active set from x_prev, one-shot workspace, primal start. x, lam: outputs
// (nx, nc). Returns daqp's exit flag (1: solved) and the iterations in *iterations.
inline int daqp_run(int nx, int nc, const double* H, const double* g, const double* C, const double* l,
                    const double* u, int* sense, DAQPSettings* settings, const double* x_prev, double* x, double* lam,
                    int* iterations) {
  std::fill(sense, sense + nc, 0);
  DAQPProblem qp = {nx, nc, 0, const_cast<double*>(H), const_cast<double*>(g), const_cast<double*>(C),
                    const_cast<double*>(u), const_cast<double*>(l), sense, nullptr, 0, 0};
  DAQPResult res = {x, lam, 0, 0, 0, 0, 0, 0, 0};
  daqp_primal_init_active(&qp, const_cast<double*>(x_prev));
  DAQPWorkspace* work = static_cast<DAQPWorkspace*>(std::calloc(1, sizeof(DAQPWorkspace)));
  work->settings = settings;
  double setup_time = 0.0;
  int flag = setup_daqp_main(&qp, work, &setup_time, DAQP_UPDATE_unconstrained | DAQP_UPDATE_eliminate);
  res.exitflag = flag;
  if (flag >= 0) {
    daqp_set_primal_start(work, const_cast<double*>(x_prev));
    daqp_solve(&res, work);
  }
  work->settings = nullptr;  // (ours: not daqp's to free)
  free_daqp_workspace(work);
  free_daqp_ldp(work);
  std::free(work);
  *iterations = res.iter;
  return res.exitflag;
}

// min 1/2 x'Hx + g'x  s.t.  l <= C x <= u  (H: nx x nx, C: nc x nx, both row-major).
// x_prev is the warm start, shared with the Python DenseQP (a view of its buffer): updated on
// success only, as there.
class DaqpQP {
 public:
  DaqpQP(int nx, int nc) : nx_(nx), nc_(nc), x_(nx), lam_(nc), sense_(nc, 0) { daqp_default_settings(&settings_); }

  int nx() const { return nx_; }
  int nc() const { return nc_; }

  // Returns true on success; x() is the solution (also when it failed: then not to be used).
  bool solve(const QPMat& H, const Eigen::VectorXd& g, const QPMat& C, const Eigen::VectorXd& l,
             const Eigen::VectorXd& u, double* x_prev) {
    int flag = daqp_run(nx_, nc_, H.data(), g.data(), C.data(), l.data(), u.data(), sense_.data(), &settings_, x_prev,
                        x_.data(), lam_.data(), &iterations_);
    bool ok = flag == 1;
    double s = 0.0;
    for (int i = 0; i < nx_; ++i) s += x_(i);
    ok = ok && std::isfinite(s);
    if (ok) std::copy(x_.data(), x_.data() + nx_, x_prev);
    return ok;
  }

  const Eigen::VectorXd& x() const { return x_; }
  int iterations() const { return iterations_; }

 private:
  int nx_, nc_;
  Eigen::VectorXd x_, lam_;
  std::vector<int> sense_;
  DAQPSettings settings_;  // daqp's defaults, as daqp.solve's keyword defaults
  int iterations_ = 0;
};

// The same QP for many rows and few variables (the robust force QP: 6 variables, 6K + 1 rows),
// solved by constraint generation: daqp on a working set of rows (those within NEAR of a bound
// at the warm start x_prev, and every row with an infinite bound), then every row is checked at
// the solution (C x: dot products); the most violated rows (at most ADD per round) join the
// working set and daqp solves again, warm-started, until no row is violated by more than TOL
// (relative to its bound's width; daqp's own primal tolerance is 1e-6 absolute). The result is
// the optimum of the full problem (its KKT conditions hold with the other rows inactive). The
// working set comes from (data, x_prev) alone, so every path that calls this gets the same x
// (solve_rows with from_previous: also from the previous call; the robust-set rows, robust_set.hpp).
// If a round is infeasible, so is the full problem (false, as DaqpQP); if a round fails otherwise
// or ROUNDS pass, the full problem is solved (DaqpQP).
class WorkingSetQP {
 public:
  static constexpr double NEAR = 0.05, TOL = 1e-9;
  static constexpr int ADD = 12, ROUNDS = 40, FIRST = 48;

  WorkingSetQP(int nx, int nc) : nx_(nx), nc_(nc), x_(nx), in_(nc, 0), full_(nx, nc) { daqp_default_settings(&settings_); }

  int nx() const { return nx_; }
  int nc() const { return nc_; }

  // The rows as a dense matrix: value s = C x, bounds l <= s <= u.
  struct DenseRows {
    const QPMat& C;
    const Eigen::VectorXd &l, &u;
    void values(const double* x, Eigen::VectorXd& s) { s.noalias() = C * Eigen::Map<const Eigen::VectorXd>(x, C.cols()); }
    double lo(int i) const { return l(i); }
    double hi(int i) const { return u(i); }
    void row(int i, double* c, double* li, double* ui) {
      Eigen::Map<Eigen::RowVectorXd>(c, C.cols()) = C.row(i);
      *li = l(i);
      *ui = u(i);
    }
    bool full(const QPMat** Cf, const Eigen::VectorXd** lf, const Eigen::VectorXd** uf) {
      *Cf = &C;
      *lf = &l;
      *uf = &u;
      return true;
    }
  };

  bool solve(const QPMat& H, const Eigen::VectorXd& g, const QPMat& C, const Eigen::VectorXd& l,
             const Eigen::VectorXd& u, double* x_prev) {
    DenseRows rows{C, l, u};
    return solve_rows(H, g, rows, x_prev);
  }

  // The same algorithm on rows given by Rows (DenseRows above; the robust-set force QP's rows
  // computed client by client, robust_set.hpp): values(x, s) sets every row's value s_i at x,
  // lo(i) <= s_i <= hi(i) its bounds (as of the last values()), row(i, c, l, u) the row as
  // l <= c x <= u for the QP, full(C, l, u) the whole problem for the fallback.
  //
  // from_previous: the first working set from the rows' values at the previous call's solution
  // (kept from its last check) instead of at x_prev: one pass over all rows fewer per call when
  // the rows change little between calls (the robust-set rows from one control step to the
  // next); the result is the same optimum (the all-rows check at the solution decides).
  template <class Rows>
  bool solve_rows(const QPMat& H, const Eigen::VectorXd& g, Rows& R, double* x_prev, bool from_previous = false) {
    Eigen::VectorXd& s = s_;
    const bool prev = from_previous && have_prev_ && s.size() == nc_;
    have_prev_ = false;
    if (!prev) {
      s.resize(nc_);
      R.values(x_prev, s);
    }
    std::fill(in_.begin(), in_.end(), 0);
    rows_.clear();
    // the first working set: rows near a bound at x_prev (the FIRST nearest), unbounded-side rows
    std::vector<std::pair<double, int>> near;
    for (int i = 0; i < nc_; ++i) {
      const double lo = R.lo(i), hi = R.hi(i), wdt = hi - lo;
      if (!(wdt < 1e19)) {  // a one-sided row (eq. 22): always in
        in_[i] = 1;
        rows_.push_back(i);
        continue;
      }
      const double margin = std::min(hi - s(i), s(i) - lo) / (0.5 * wdt);
      if (margin < NEAR) near.emplace_back(margin, i);
    }
    if (static_cast<int>(near.size()) > FIRST) {
      std::partial_sort(near.begin(), near.begin() + FIRST, near.end());
      near.resize(FIRST);
    }
    for (const auto& p : near) {
      in_[p.second] = 1;
      rows_.push_back(p.second);
    }
    iterations_ = 0;
    rounds_ = 0;
    std::vector<double> xs(x_prev, x_prev + nx_);
    int built = 0;  // rows_[0 .. built) are in Cw_, lw_, uw_
    for (; rounds_ < ROUNDS; ++rounds_) {
      const int m = static_cast<int>(rows_.size());
      Cw_.conservativeResize(m, nx_);
      lw_.conservativeResize(m);
      uw_.conservativeResize(m);
      for (int j = built; j < m; ++j) R.row(rows_[j], Cw_.row(j).data(), &lw_(j), &uw_(j));
      built = m;
      lam_.resize(std::max(m, 1));
      sense_.assign(std::max(m, 1), 0);
      int it = 0;
      const int flag = daqp_run(nx_, m, H.data(), g.data(), Cw_.data(), lw_.data(), uw_.data(), sense_.data(),
                                &settings_, xs.data(), x_.data(), lam_.data(), &it);
      iterations_ += it;
      if (flag == -1) return false;  // infeasible: so is the full problem (it has these rows and more)
      if (flag != 1 || !x_.allFinite()) break;
      R.values(x_.data(), s);
      std::vector<std::pair<double, int>> viol;
      for (int i = 0; i < nc_; ++i) {
        if (in_[i]) continue;
        const double lo = R.lo(i), hi = R.hi(i);
        const double scale = TOL * std::max(1.0, 0.5 * (hi - lo));
        const double v = std::max(s(i) - hi, lo - s(i));
        if (v > scale) viol.emplace_back(-v / std::max(1e-300, 0.5 * (hi - lo)), i);
      }
      if (viol.empty()) {
        std::copy(x_.data(), x_.data() + nx_, x_prev);
        have_prev_ = true;
        return true;
      }
      const int add = std::min<int>(ADD, static_cast<int>(viol.size()));
      std::partial_sort(viol.begin(), viol.begin() + add, viol.end());
      for (int j = 0; j < add; ++j) {
        in_[viol[j].second] = 1;
        rows_.push_back(viol[j].second);
      }
      std::copy(x_.data(), x_.data() + nx_, xs.begin());
    }
    // (not converged, or a round failed): the full problem
    ++fallbacks_;
    const QPMat* Cf = nullptr;
    const Eigen::VectorXd *lf = nullptr, *uf = nullptr;
    bool ok = R.full(&Cf, &lf, &uf) && full_.solve(H, g, *Cf, *lf, *uf, x_prev);
    x_ = full_.x();
    iterations_ += full_.iterations();
    if (ok) R.values(x_.data(), s);  // (the values at the solution, for the caller)
    have_prev_ = ok;
    return ok;
  }

  // every row's value at the last solution (after solve_rows returned true)
  const Eigen::VectorXd& values() const { return s_; }

  const Eigen::VectorXd& x() const { return x_; }
  int iterations() const { return iterations_; }
  int rounds() const { return rounds_; }
  int working_rows() const { return static_cast<int>(rows_.size()); }
  long fallbacks() const { return fallbacks_; }

 private:
  int nx_, nc_;
  Eigen::VectorXd x_, lam_;
  std::vector<char> in_;
  std::vector<int> rows_;
  std::vector<int> sense_;
  QPMat Cw_;
  Eigen::VectorXd lw_, uw_, s_;
  DAQPSettings settings_;
  DaqpQP full_;
  int iterations_ = 0, rounds_ = 0;
  long fallbacks_ = 0;
  bool have_prev_ = false;  // s_ holds every row's value at the last solution
};

}  // namespace orbitgrasp

#endif  // ORBITGRASP_WITH_DAQP
