// orbitgrasp._core, the rigid-body terms of one Pinocchio model at (q, v): M, C, dM/dt = C + C^T,
// J and dJ/dt of one frame (LOCAL_WORLD_ALIGNED) and its pose. Mirrors
// orbitgrasp.model.dynamics.ServicerDynamics.
//
// This header names no Pinocchio type: the model lives behind a pointer, and only terms.cpp
// includes Pinocchio (its algorithm headers, with the wheel's explicit instantiations: the
// algorithms themselves are linked from libpinocchio_default). The other translation units
// compile with Eigen alone, in parallel.

#pragma once

#include <Eigen/Dense>
#include <memory>
#include <vector>

namespace orbitgrasp {

// One joint after the universe: kind 0 = free flyer, 1 = revolute about `axis`, 2 = revolute
// about z; its placement (R, p) in the parent joint's frame and its whole rigid inertia (mass,
// lever, rotational inertia about the centre of mass).
struct JointSpec {
  int kind = 0, parent = 0;
  Eigen::Vector3d axis = Eigen::Vector3d::Zero();
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  double mass = 0.0;
  Eigen::Vector3d lever = Eigen::Vector3d::Zero();
  Eigen::Matrix3d inertia = Eigen::Matrix3d::Zero();
};

class Terms {
 public:
  Terms();
  ~Terms();
  Terms(Terms&&) noexcept;
  Terms& operator=(Terms&&) noexcept;

  // A new model from `joints` and the frame (parent joint, placement) whose J is wanted.
  void build(const std::vector<JointSpec>& joints, int frame_parent, const Eigen::Matrix3d& frame_R,
             const Eigen::Vector3d& frame_p);
  // crba (M symmetrized), the Coriolis matrix, the frame's J, dJ/dt and pose at (q, v).
  void evaluate(const Eigen::VectorXd& q, const Eigen::VectorXd& v);
  int nv() const { return nv_; }

  Eigen::MatrixXd M, C, Mdot;
  Eigen::Matrix<double, 6, Eigen::Dynamic> J, dJ;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d p = Eigen::Vector3d::Zero();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  int nv_ = 0;
};

}  // namespace orbitgrasp
