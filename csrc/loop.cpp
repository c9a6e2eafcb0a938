// orbitgrasp._core: daqp in C (qp.hpp) and the compiled mission loop (loop.hpp), with their
// bindings; without daqp's sources (ORBITGRASP_WITH_DAQP undefined) only HAS_LOOP = False.

#include "core.hpp"
#include "loop.hpp"
#include "qp.hpp"
#include "robust_set.hpp"

namespace orbitgrasp {

void bind_loop(py::module_& m) {
#ifdef ORBITGRASP_WITH_DAQP
  m.attr("HAS_LOOP") = true;
  m.attr("HAS_ACTUATORS") = true;  // Loop models actuation/nonideal.py's command path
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
  py::class_<WorkingSetQP>(m, "WorkingSetQP")
      .def(py::init<int, int>(), py::arg("nx"), py::arg("nc"))
      .def("solve",
           [](WorkingSetQP& qp, const QPMat& H, const VectorXd& g, const QPMat& C, const VectorXd& l, const VectorXd& u,
              py::array_t<double, py::array::c_style> x_prev) {
             if (H.rows() != qp.nx() || H.cols() != qp.nx() || g.size() != qp.nx() || C.rows() != qp.nc() ||
                 C.cols() != qp.nx() || l.size() != qp.nc() || u.size() != qp.nc() || x_prev.size() != qp.nx())
               throw std::invalid_argument("WorkingSetQP.solve: sizes do not match (nx, nc)");
             bool ok = qp.solve(H, g, C, l, u, x_prev.mutable_data());
             return py::make_tuple(VectorXd(qp.x()), ok, qp.iterations());
           },
           "DaqpQP.solve by constraint generation (many rows, few variables; csrc/qp.hpp): (x, ok, iterations)")
      .def_property_readonly("rounds", &WorkingSetQP::rounds)
      .def_property_readonly("working_rows", &WorkingSetQP::working_rows)
      .def_property_readonly("fallbacks", &WorkingSetQP::fallbacks);
  m.def(
      "robust_set_solve",
      [](Core& c, WorkingSetQP& qp, const Vec6& F_c_max, py::array_t<double, py::array::c_style> x_prev) {
        if (x_prev.size() != 6) throw std::invalid_argument("robust_set_solve: x_prev has 6 values");
        Vec6 x = Vec6::Zero();
        bool active = false;
        const bool ok = robust_set_solve(c, qp, F_c_max, x_prev.mutable_data(), &x, &active);
        return py::make_tuple(x, ok, qp.iterations(), active);
      },
      py::arg("core"), py::arg("qp"), py::arg("F_c_max"), py::arg("x_prev"),
      "the robust-set force QP on the core's clients (csrc/robust_set.hpp), warm-started from x_prev (updated on "
      "success): (x, ok, iterations, active)");
  py::class_<Loop>(m, "Loop")
      .def(py::init<Core&, const py::dict&, const py::dict&>(), py::keep_alive<1, 2>())
      .def("run", &Loop::run)
      .def("take", &Loop::take)
      .def("take_wrench", &Loop::take_wrench)
      .def("plant_step", &Loop::plant_step_only)
      .def("period_start", &Loop::period_start)
      .def("period_end", &Loop::period_end)
      .def("set_basilisk", &Loop::set_basilisk)
      .def("basilisk_tick", &Loop::basilisk_tick)
      .def("set_window", &Loop::set_window)
      .def("set_flight", &Loop::set_flight)
      .def("flight_taken", &Loop::flight_taken)
      .def_static("attitude_mean_at_gyro", &Loop::attitude_mean_at_gyro)
      .def("set_rows", &Loop::set_rows)
      .def("rows", &Loop::rows)
      .def_property_readonly("row_width", &Loop::row_width)
      .def("record_timing", &Loop::record_timing, py::arg("capacity"))
      .def("timing", &Loop::timing)
      .def_readonly("F_e", &Loop::F_e_)
      .def_readonly("applied", &Loop::applied_)
      .def_readonly("saturated", &Loop::saturated_)
      .def_readonly("force_ok", &Loop::force_ok_)
      .def_readonly("force_active", &Loop::force_active_)
      .def_readonly("torque_ok", &Loop::torque_ok_)
      .def_readonly("torque_active", &Loop::torque_active_)
      .def_readonly("ref_R", &Loop::ref_R_)
      .def_readonly("ref_p", &Loop::ref_p_)
      .def_readonly("ref_v", &Loop::ref_v_)
      .def_readonly("ref_a", &Loop::ref_a_)
      .def_readonly("ref_blended", &Loop::ref_blended_);
  m.attr("LOOP_HAS_WINDOW") = true;
  m.attr("HAS_FLIGHT") = true;  // Loop.set_flight: the gyro's instants and the client estimate (sensing/feed.py)
  m.attr("HAS_WORKING_SET_QP") = true;
  m.attr("LOOP_HAS_PERIODS") = true;  // period_start, period_end: a plant stepped elsewhere
  m.attr("LOOP_HAS_BASILISK_TICK") = true;  // set_basilisk, basilisk_tick: the Basilisk engine's tick in one call
  m.attr("LOOP_HAS_ROWS") = true;  // Loop.set_rows: log rows inside a block (fastloop.CompiledLoop._rows)
#else
  m.attr("HAS_LOOP") = false;
#endif
}

}  // namespace orbitgrasp
