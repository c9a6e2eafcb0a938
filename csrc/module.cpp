// orbitgrasp._core: the Python module of the compiled core. Its translation units compile in
// parallel (setup.py): terms.cpp (the only one with Pinocchio: the rigid-body terms), this one
// (the controller core of core.hpp and its bindings), loop.cpp (daqp in C, qp.hpp, and the
// compiled mission loop, loop.hpp, with their bindings).

#include "core.hpp"

#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

namespace py = pybind11;

namespace orbitgrasp {

void bind_loop(py::module_& m);  // loop.cpp

// The joint list of orbitgrasp.control.compiled.model_spec: (kind, parent, axis, R, p, mass,
// lever, inertia) per joint after the universe.
static std::vector<JointSpec> joint_specs(const py::list& joints) {
  std::vector<JointSpec> out;
  for (const auto& item : joints) {
    auto t = item.cast<py::tuple>();
    if (t.size() != 8) throw std::invalid_argument("a joint is (kind, parent, axis, R, p, mass, lever, inertia)");
    JointSpec js;
    js.kind = t[0].cast<int>();
    js.parent = t[1].cast<int>();
    js.axis = t[2].cast<Vector3d>();
    js.R = t[3].cast<Matrix3d>();
    js.p = t[4].cast<Vector3d>();
    js.mass = t[5].cast<double>();
    js.lever = t[6].cast<Vector3d>();
    js.inertia = t[7].cast<Matrix3d>();
    out.push_back(js);
  }
  return out;
}

}  // namespace orbitgrasp

PYBIND11_MODULE(_core, m) {
  using namespace orbitgrasp;
  m.doc() = "Compiled path of the unified controller and its mission loop (see csrc/ and orbitgrasp.control.compiled)";
  using RP = py::return_value_policy;
  py::class_<Core>(m, "Core")
      .def(py::init<int, int>(), py::arg("n"), py::arg("r"))
      .def("set_servicer", [](Core& c, const py::list& joints, int fp, const Matrix3d& fR, const Vector3d& fpos) {
        c.set_servicer(joint_specs(joints), fp, fR, fpos);
      })
      .def("set_combined", [](Core& c, const py::list& joints, int fp, const Matrix3d& fR, const Vector3d& fpos) {
        c.set_combined(joint_specs(joints), fp, fR, fpos);
      })
      .def("set_client", [](Core& c, const py::list& joints, int fp, const Matrix3d& fR, const Vector3d& fpos,
                            const Matrix3d& eeR_c, const Vector3d& eep_c) {
        c.set_client(joint_specs(joints), fp, fR, fpos, eeR_c, eep_c);
      })
      .def("set_gains", &Core::set_gains)
      .def("set_torque_qp", &Core::set_torque_qp)
      .def("nominal", &Core::nominal)
      .def("force_problem", &Core::force_problem)
      .def("set_client_set", &Core::set_client_set, py::arg("masses"), py::arg("coms"), py::arg("inertias"), py::arg("margin"))
      .def("set_size", &Core::set_size)
      .def("force_active", &Core::force_active)
      .def("torque_problem", &Core::torque_problem)
      .def("finish", &Core::finish)
      .def("dynamics", &Core::dynamics)
      .def("manipulability", &Core::manipulability)
      .def("orientation_error", &Core::orientation_error)
#define RO(name) .def_readonly(#name, &Core::name, RP::reference_internal)
      RO(JN) RO(JN_inv) RO(dJN) RO(Lambda) RO(Lambda_n) RO(K_Dn) RO(Ne) RO(dNe) RO(mu_blocks)
      RO(Gamma_mu) RO(Gamma_T2) RO(Gamma_bar) RO(Gamma) RO(Fp) RO(F_mu) RO(v_N) RO(q_err) RO(dq_err)
      RO(dx_e) RO(v_e) RO(dv_e) RO(stiff_e) RO(F_e_nom) RO(F_c_est) RO(E) RO(S_) RO(f_) RO(Bf) RO(S_set) RO(f_set)
      RO(Bt) RO(tV) RO(qc) RO(vc)
#undef RO
  // the QP data as writable views (daqp takes writable C-ordered buffers; it does not write them)
#define QPM(name) .def_property_readonly(#name, [](Core& c) -> Eigen::Ref<RowMat> { return c.name; }, RP::reference_internal)
#define QPV(name) .def_property_readonly(#name, [](Core& c) -> Eigen::Ref<VectorXd> { return c.name; }, RP::reference_internal)
      QPM(fH) QPM(fC) QPM(tH) QPM(tC) QPV(fg) QPV(fl) QPV(fu) QPV(tg) QPV(tl) QPV(tu)
#undef QPM
#undef QPV
      .def_property_readonly("M", [](const Core& c) { return c.ts_.M; })
      .def_property_readonly("ee_rotation", [](const Core& c) { return c.ts_.R; })
      .def_property_readonly("ee_position", [](const Core& c) { return c.ts_.p; });
  bind_loop(m);
}
