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
#include <vector>

extern "C" {
#include "api.h"
}

namespace orbitgrasp {

using QPMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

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
    std::fill(sense_.begin(), sense_.end(), 0);
    DAQPProblem qp = {nx_, nc_, 0, const_cast<double*>(H.data()), const_cast<double*>(g.data()),
                      const_cast<double*>(C.data()), const_cast<double*>(u.data()), const_cast<double*>(l.data()),
                      sense_.data(), nullptr, 0, 0};
    DAQPResult res = {x_.data(), lam_.data(), 0, 0, 0, 0, 0, 0, 0};
    daqp_primal_init_active(&qp, x_prev);
    DAQPWorkspace* work = static_cast<DAQPWorkspace*>(std::calloc(1, sizeof(DAQPWorkspace)));
    work->settings = &settings_;
    double setup_time = 0.0;
    int flag = setup_daqp_main(&qp, work, &setup_time, DAQP_UPDATE_unconstrained | DAQP_UPDATE_eliminate);
    res.exitflag = flag;
    if (flag >= 0) {
      daqp_set_primal_start(work, x_prev);
      daqp_solve(&res, work);
    }
    work->settings = nullptr;  // (ours: not daqp's to free)
    free_daqp_workspace(work);
    free_daqp_ldp(work);
    std::free(work);
    iterations_ = res.iter;
    bool ok = res.exitflag == 1;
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

}  // namespace orbitgrasp

#endif  // ORBITGRASP_WITH_DAQP
