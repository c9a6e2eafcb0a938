// orbitgrasp._core: the Python module of the compiled core. Its translation units compile in
// parallel (setup.py): terms.cpp (the only one with Pinocchio: the rigid-body terms), this one
// (the controller core of core.hpp and its bindings), loop.cpp (daqp in C, qp.hpp, and the
// compiled mission loop, loop.hpp, with their bindings).

#include "core.hpp"
#include "orbit.hpp"
#include "reference.hpp"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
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

// The approach references (reference.hpp), built by orbitgrasp.reference.CompiledApproach.
static void bind_reference(py::module_& m) {
  using Arr = py::array_t<double, py::array::c_style>;
  m.attr("HAS_REFERENCE") = true;
  m.attr("REFERENCE_HAS_CW") = true;  // ApproachReference: the CoM's Clohessy-Wiltshire motion (com_n)
  py::class_<ApproachReference>(m, "ApproachReference")
      .def(py::init([](const py::dict& s) {
             ApproachReferenceData d;
             auto vec = [&](const char* k) { return s[k].cast<std::vector<double>>(); };
             auto num = [&](const char* k) { return s[k].cast<double>(); };
             d.ts = vec("ts");
             d.t_old = vec("t_old");
             d.h = vec("h");
             d.coef = vec("coef");
             d.t0 = num("t0");
             d.horizon = num("horizon");
             d.I = vec("I");
             d.neg_I_inv = vec("neg_I_inv");
             d.R_cg = vec("R_cg");
             d.p_cg = vec("p_cg");
             d.p0 = vec("p0");
             d.v0 = vec("v0");
             d.t_a = num("t_a");
             d.p_off0 = vec("p_off0");
             d.phi0 = vec("phi0");
             d.axis = vec("axis");
             d.axis_outer = vec("axis_outer");
             d.angle0 = num("angle0");
             d.q0 = vec("q0");
             d.dq = vec("dq");
             d.joint_t0 = num("joint_t0");
             d.joint_t_a = num("joint_t_a");
             if (s.contains("com_n")) {  // in orbit: CWRelativeMotion
               d.com_n = num("com_n");
               d.com_t0 = num("com_t0");
               d.com_R0 = vec("com_R0");
               d.com_x0 = vec("com_x0");
             }
             return new ApproachReference(std::move(d));
           }),
           py::arg("spec"))
      .def("fill",
           [](ApproachReference& r, const Arr& times, Arr R, Arr p, Arr v, Arr a, Arr q, Arr dq, Arr ddq) {
             const py::ssize_t k = times.size(), n = static_cast<py::ssize_t>(r.n());
             if (R.size() < 9 * k || p.size() < 3 * k || v.size() < 6 * k || a.size() < 6 * k || q.size() < n * k ||
                 dq.size() < n * k || ddq.size() < n * k)
               throw std::invalid_argument("ApproachReference.fill: an output is smaller than the times need");
             const double* t = times.data();
             double *Rm = R.mutable_data(), *pm = p.mutable_data(), *vm = v.mutable_data(), *am = a.mutable_data();
             double *qm = q.mutable_data(), *dqm = dq.mutable_data(), *ddqm = ddq.mutable_data();
             for (py::ssize_t i = 0; i < k; ++i)
               r.eval(t[i], Rm + 9 * i, pm + 3 * i, vm + 6 * i, am + 6 * i, qm + n * i, dqm + n * i, ddqm + n * i);
           },
           "the references at times (k): into R (k, 3, 3), p (k, 3), v (k, 6), a (k, 6), q, dq, ddq (k, n)")
      .def("at",
           [](ApproachReference& r, double t) {
             const py::ssize_t n = static_cast<py::ssize_t>(r.n());
             Arr R({3, 3}), p(3), v(6), a(6), q(n), dq(n), ddq(n);
             r.eval(t, R.mutable_data(), p.mutable_data(), v.mutable_data(), a.mutable_data(), q.mutable_data(),
                    dq.mutable_data(), ddq.mutable_data());
             return py::make_tuple(R, p, v, a, q, dq, ddq);
           },
           "(R, p, v, a, q, dq, ddq) at time t")
      .def("grasp",
           [](ApproachReference& r, double t) {
             Arr R({3, 3}), p(3), v(6), a(6);
             double w[3], dw[3];
             double* vm = v.mutable_data();
             double* am = a.mutable_data();
             r.grasp_state(t, R.mutable_data(), p.mutable_data(), vm, w, am, dw);
             for (int i = 0; i < 3; ++i) {
               vm[3 + i] = w[i];
               am[3 + i] = dw[i];
             }
             return py::make_tuple(R, p, v, a);
           },
           "the predicted grasp frame (R, p, [v; w], [dv/dt; dw/dt]) at time t");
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
      .def("set_integral", [](Core& c, const Vec6& K_a, const Vec6& K_p, double dt) {  // integral.hpp
        c.integral.K_I[0] = K_a;
        c.integral.K_I[1] = K_p;
        c.integral.dt = dt;
        c.integral.reset();
      })
      .def("reset_integral", [](Core& c) { c.integral.reset(); })
      .def_property_readonly("integral_xi", [](const Core& c) { return Vec6(c.integral.xi); })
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
  bind_reference(m);
  bind_orbit(m);  // orbit.hpp: the gravity-gradient torques of the Basilisk plant's bodies
}
