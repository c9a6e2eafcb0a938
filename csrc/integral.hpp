// The integral term of the end-effector task (issue 18: joint friction against soft gains).
//
// eq. (15) with an integral of the pose error added to T1's feedback:
//   F'_e += K_Ie xi,   xi_k = xi_(k-1) + dt dx_e,k   (backward Euler, dx_e = [p_d - p; d_eps])
// per phase (K_Ie of the approach and of the post-grasp phase; zero: no term, and no
// arithmetic at all, so a scenario without it is unchanged to the last digit). xi restarts from
// zero when the phase changes (the grasp) and on reset(). The numpy reference is
// orbitgrasp.control.law.TaskIntegral; tests/test_compiled.py compares the two.
#pragma once

#include <Eigen/Dense>

namespace orbitgrasp {

struct TaskIntegral {
  using V6 = Eigen::Matrix<double, 6, 1>;
  V6 K_I[2] = {V6::Zero(), V6::Zero()};
  double dt = 1e-3;
  V6 xi = V6::Zero();
  int phase = -1;  // the phase xi belongs to (-1: none yet)

  bool on(bool post) const { return (K_I[post].array() != 0.0).any(); }
  void reset() {
    xi.setZero();
    phase = -1;
  }
  // one control step: integrate dx_e and add K_Ie xi to F'_e (F: T1's 6 rows of F')
  template <class Rows>
  void add(bool post, const V6& dx_e, Rows&& F) {
    if (!on(post)) return;
    if (phase != static_cast<int>(post)) {
      xi.setZero();
      phase = static_cast<int>(post);
    }
    xi += dt * dx_e;
    F += K_I[post].cwiseProduct(xi);
  }
};

}  // namespace orbitgrasp
