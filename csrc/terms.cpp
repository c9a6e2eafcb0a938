// orbitgrasp._core: the one translation unit that includes Pinocchio (see terms.hpp). Only the
// algorithm headers the terms need, with PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION (set by
// setup.py, as the wheel's CMake config sets it for its users): the calls below match the
// explicit instantiations of libpinocchio_default (double, the default joint collection,
// Eigen::Ref arguments), so the joint visitors are not compiled here but linked.

#include "terms.hpp"

#include <stdexcept>
#include <string>

#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/rnea.hpp>

namespace pin = pinocchio;

namespace orbitgrasp {

struct Terms::Impl {
  pin::Model model;
  pin::Data data;
  pin::FrameIndex frame = 0;
  Impl() : data(model) {}
};

Terms::Terms() : impl_(new Impl) {}
Terms::~Terms() = default;
Terms::Terms(Terms&&) noexcept = default;
Terms& Terms::operator=(Terms&&) noexcept = default;

void Terms::build(const std::vector<JointSpec>& joints, int frame_parent, const Eigen::Matrix3d& frame_R,
                  const Eigen::Vector3d& frame_p) {
  pin::Model model;
  for (const JointSpec& js : joints) {
    const pin::SE3 placement(js.R, js.p);
    const pin::Inertia I(js.mass, js.lever, js.inertia);
    const std::string name = "j" + std::to_string(model.njoints);
    pin::JointModel jm;  // the variant: Model::addJoint is instantiated for it in the library
    if (js.kind == 0)
      jm = pin::JointModelFreeFlyer();
    else if (js.kind == 1)
      jm = pin::JointModelRevoluteUnaligned(js.axis);
    else if (js.kind == 2)
      jm = pin::JointModelRZ();
    else
      throw std::invalid_argument("unsupported joint kind " + std::to_string(js.kind));
    if (js.parent < 0 || js.parent >= model.njoints) throw std::invalid_argument("joint parent out of range");
    const pin::JointIndex id = model.addJoint(static_cast<pin::JointIndex>(js.parent), jm, placement, name);
    model.appendBodyToJoint(id, I, pin::SE3::Identity());
  }
  if (frame_parent < 0 || frame_parent >= model.njoints) throw std::invalid_argument("frame parent out of range");
  impl_->frame = model.addFrame(
      pin::Frame("frame", static_cast<pin::JointIndex>(frame_parent), pin::SE3(frame_R, frame_p), pin::OP_FRAME));
  impl_->model = model;
  impl_->data = pin::Data(impl_->model);
  nv_ = impl_->model.nv;
  M.setZero(nv_, nv_);
  C.setZero(nv_, nv_);
  Mdot.setZero(nv_, nv_);
  J.setZero(6, nv_);
  dJ.setZero(6, nv_);
}

void Terms::evaluate(const Eigen::VectorXd& q, const Eigen::VectorXd& v) {
  const pin::Model& model = impl_->model;
  pin::Data& data = impl_->data;
  const pin::FrameIndex frame = impl_->frame;
  using CRefV = Eigen::Ref<const Eigen::VectorXd>;
  const CRefV qr(q), vr(v);
  pin::crba(model, data, qr, pin::Convention::LOCAL);
  M = data.M;
  M.triangularView<Eigen::StrictlyLower>() = M.transpose().triangularView<Eigen::StrictlyLower>();
  C = pin::computeCoriolisMatrix(model, data, qr, vr);
  Mdot = C + C.transpose();
  pin::computeJointJacobiansTimeVariation(model, data, qr, vr);
  pin::updateFramePlacement(model, data, frame);
  J.setZero();
  dJ.setZero();
  pin::getFrameJacobian(model, data, frame, pin::LOCAL_WORLD_ALIGNED, J);
  pin::getFrameJacobianTimeVariation(model, data, frame, pin::LOCAL_WORLD_ALIGNED, dJ);
  R = data.oMf[frame].rotation();
  p = data.oMf[frame].translation();
}

}  // namespace orbitgrasp
