// The gravity-gradient torques of the Basilisk plant's bodies (plants/basilisk.py
// BasiliskPlant._write_gravity_gradient) in one call: orbit/gravity_gradient.py's formula
// tau = 3 mu / R^3 u x (I u) (u = r / R, r the CoM's position from the central body's centre),
// evaluated in each body's principal axes (I diagonal), with the same operations in the same
// order as gravity_gradient_torque(mu, r, inertia, rotation). The Python function stays the
// readable reference; tests/test_orbit.py checks that both agree. SI units.

#pragma once

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <vector>

namespace orbitgrasp {

namespace py = pybind11;

// For body k (MjData row bodies[k]): r = r_ref + xipos, in principal axes r_p = R_i^T r
// (R_i = ximat, row-major), tau_p = 3 mu / R^3 (u x I u) with I = diag(inertia[k]); world[k] =
// R_i tau_p; site[k] = iframe[k] tau_p (iframe: principal axes -> the body frame's, row-major);
// with addresses (one per body, else empty) site[k] is also written to the 3 doubles there
// (a Basilisk TorqueAtSiteMsg payload). Returns the largest |tau| (N m).
inline double gravity_gradient_batch(double mu, const Eigen::Vector3d& r_ref,
                                     const py::array_t<double, py::array::c_style>& xipos,
                                     const py::array_t<double, py::array::c_style>& ximat,
                                     const py::array_t<std::int64_t, py::array::c_style>& bodies,
                                     const py::array_t<double, py::array::c_style>& inertia,
                                     const py::array_t<double, py::array::c_style>& iframe,
                                     py::array_t<double, py::array::c_style> world,
                                     py::array_t<double, py::array::c_style> site,
                                     const std::vector<std::uintptr_t>& addresses) {
  const py::ssize_t k = bodies.size(), nb = xipos.size() / 3;
  if (inertia.size() != 3 * k || iframe.size() != 9 * k || world.size() != 3 * k || site.size() != 3 * k ||
      ximat.size() != 9 * nb || (!addresses.empty() && static_cast<py::ssize_t>(addresses.size()) != k))
    throw std::invalid_argument("gravity_gradient_batch: arrays of the wrong size");
  const double *xp = xipos.data(), *xm = ximat.data(), *I = inertia.data(), *Q = iframe.data();
  const std::int64_t* b = bodies.data();
  double *w = world.mutable_data(), *s = site.mutable_data();
  double peak = 0.0;
  for (py::ssize_t i = 0; i < k; ++i) {
    if (b[i] < 0 || b[i] >= nb) throw std::invalid_argument("gravity_gradient_batch: a body index out of range");
    const double* R = xm + 9 * b[i];
    double r[3];
    for (int j = 0; j < 3; ++j) r[j] = xp[3 * b[i] + j] + r_ref(j);
    double rp[3];  // R^T r
    for (int j = 0; j < 3; ++j) rp[j] = R[j] * r[0] + R[3 + j] * r[1] + R[6 + j] * r[2];
    const double dist = std::sqrt(rp[0] * rp[0] + rp[1] * rp[1] + rp[2] * rp[2]);
    if (!(std::isfinite(dist) && dist > 0.0))
      throw std::invalid_argument("the distance to the central body must be positive and finite");
    const double u[3] = {rp[0] / dist, rp[1] / dist, rp[2] / dist};
    const double* Ik = I + 3 * i;
    const double v[3] = {Ik[0] * u[0], Ik[1] * u[1], Ik[2] * u[2]};
    const double c = 3.0 * mu / (dist * dist * dist);
    const double t[3] = {c * (u[1] * v[2] - u[2] * v[1]), c * (u[2] * v[0] - u[0] * v[2]),
                         c * (u[0] * v[1] - u[1] * v[0])};
    const double* Qk = Q + 9 * i;
    for (int j = 0; j < 3; ++j) {
      w[3 * i + j] = R[3 * j] * t[0] + R[3 * j + 1] * t[1] + R[3 * j + 2] * t[2];
      s[3 * i + j] = Qk[3 * j] * t[0] + Qk[3 * j + 1] * t[1] + Qk[3 * j + 2] * t[2];
    }
    if (!addresses.empty()) {
      double* out = reinterpret_cast<double*>(addresses[i]);
      for (int j = 0; j < 3; ++j) out[j] = s[3 * i + j];
    }
    peak = std::max(peak, std::sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]));
  }
  return peak;
}

inline void bind_orbit(py::module_& m) {
  m.def("gravity_gradient_batch", &gravity_gradient_batch, py::arg("mu"), py::arg("r_ref"), py::arg("xipos"),
        py::arg("ximat"), py::arg("bodies"), py::arg("inertia"), py::arg("iframe"), py::arg("world"), py::arg("site"),
        py::arg("addresses"),
        "gravity-gradient torques of the bodies (csrc/orbit.hpp): world and site axes, written to the addresses "
        "if given; returns the largest magnitude");
}

}  // namespace orbitgrasp
