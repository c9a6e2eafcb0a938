// orbitgrasp._core: the Python module of the compiled core (core.hpp: the controller's
// equations; qp.hpp: daqp in C; loop.hpp: the compiled mission loop). One translation unit, so
// that Pinocchio's headers are compiled once.

#include "core.hpp"
#include "loop.hpp"
#include "qp.hpp"

PYBIND11_MODULE(_core, m) {
  m.doc() = "Compiled path of the unified controller and its mission loop (see csrc/ and orbitgrasp.control.compiled)";
  using RP = py::return_value_policy;
  py::class_<Core>(m, "Core")
      .def(py::init<int, int>(), py::arg("n"), py::arg("r"))
      .def("set_servicer", &Core::set_servicer)
      .def("set_combined", &Core::set_combined)
      .def("set_client", &Core::set_client)
      .def("set_gains", &Core::set_gains)
      .def("set_torque_qp", &Core::set_torque_qp)
      .def("nominal", &Core::nominal)
      .def("force_problem", &Core::force_problem)
      .def("torque_problem", &Core::torque_problem)
      .def("finish", &Core::finish)
      .def("dynamics", &Core::dynamics)
      .def("manipulability", &Core::manipulability)
      .def("orientation_error", &Core::orientation_error)
#define RO(name) .def_readonly(#name, &Core::name, RP::reference_internal)
      RO(JN) RO(JN_inv) RO(dJN) RO(Lambda) RO(Lambda_n) RO(K_Dn) RO(Ne) RO(dNe) RO(mu_blocks)
      RO(Gamma_mu) RO(Gamma_T2) RO(Gamma_bar) RO(Gamma) RO(Fp) RO(F_mu) RO(v_N) RO(q_err) RO(dq_err)
      RO(dx_e) RO(v_e) RO(dv_e) RO(stiff_e) RO(F_e_nom) RO(F_c_est) RO(E) RO(S_) RO(f_) RO(Bf)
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

#ifdef ORBITGRASP_WITH_DAQP
  m.attr("HAS_LOOP") = true;
  py::class_<DaqpQP>(m, "DaqpQP")
      .def(py::init<int, int>(), py::arg("nx"), py::arg("nc"))
      .def("solve",
           [](DaqpQP& qp, const QPMat& H, const VectorXd& g, const QPMat& C, const VectorXd& l, const VectorXd& u,
              py::array_t<double, py::array::c_style> x_prev) {
             if (H.rows() != qp.nx() || H.cols() != qp.nx() || g.size() != qp.nx() || C.rows() != qp.nc() ||
                 C.cols() != qp.nx() || l.size() != qp.nc() || u.size() != qp.nc() || x_prev.size() != qp.nx())
               throw std::invalid_argument("DaqpQP.solve: sizes do not match (nx, nc)");
             bool ok = qp.solve(H, g, C, l, u, x_prev.mutable_data());
             return py::make_tuple(VectorXd(qp.x()), ok, qp.iterations());
           },
           "min 1/2 x'Hx + g'x, l <= C x <= u, warm-started from x_prev (updated on success): (x, ok, iterations)");
  py::class_<Loop>(m, "Loop")
      .def(py::init<Core&, const py::dict&, const py::dict&>(), py::keep_alive<1, 2>())
      .def("run", &Loop::run)
      .def("take", &Loop::take)
      .def("record_timing", &Loop::record_timing, py::arg("capacity"))
      .def("timing", &Loop::timing)
      .def_readonly("F_e", &Loop::F_e_)
      .def_readonly("applied", &Loop::applied_)
      .def_readonly("saturated", &Loop::saturated_)
      .def_readonly("force_ok", &Loop::force_ok_)
      .def_readonly("force_active", &Loop::force_active_)
      .def_readonly("torque_ok", &Loop::torque_ok_)
      .def_readonly("torque_active", &Loop::torque_active_);
#else
  m.attr("HAS_LOOP") = false;
#endif
}
