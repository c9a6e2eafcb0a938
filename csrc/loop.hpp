// orbitgrasp._core, the compiled mission loop: many control steps of orbitgrasp.mission's loop in
// one call (issue 6: a SIM mission at >= 10 x realtime).
//
// One step is what the Python loop does between two plant steps, in the same order and with the
// same arithmetic:
//   measure   MujocoPlant.measure, SensorModel.apply (sensing/noise.py: noise from the same block of
//             standard normals, the same delay buffer, both Python's arrays, updated in place)
//             and UnifiedController._checked_state: q, v and the grasp wrench from MjData's
//             arrays, checked (finite, unit quaternions);
//   control   UnifiedController._step_compiled: Core::nominal, the force QP (eqs. 19-22) and the
//             torque QP (eqs. 23-25) solved by daqp in C (qp.hpp) with the Python QPs' warm-start
//             buffers, the torque QP's best-effort fallback when it is infeasible (best_effort),
//             Core::finish (eq. 16), the guard on |Gamma|;
//   apply     MujocoPlant.apply: clip to the actuator limits, wheel speed limit, qfrc_applied;
//   peaks     the Recorder's peak_* columns;
//   plant     MujocoPlant.step: MuJoCo's RK4 (or its own step) through the C functions of the
//             libmujoco the Python bindings loaded, then the finiteness check;
//   monitor   MujocoPlant.step's bookkeeping: the actuator impulses (trapezoidal in the base's
//             rotation), the joint-limit hits (counted here, handed over by take()), the grasp
//             pair's exemption (MujocoPlant.update_grasp_exemption: the handle's TOOL affinity bit
//             off within the grasp envelope and after the latch closes), the clearance of every
//             other colliding pair (mj_geomDistance) and its minimum. An overlapping pair ends
//             the block after that step (LOOP_EVENT): Python reads the contacts and records it.
//   window    the approach's capture window (set_window; run(..., window = true)): before a step
//             at or after the first capture check, MujocoPlant.capture_check on the true state;
//             within the tolerances (to 1e-9 of them) or past the deadline, Python takes the step
//             (it closes the latch or ends the mission). After the approach time, the hand-over
//             reference of UnifiedController.reference (the predicted grasp frame blended into
//             the measured one, quintic over handover_time) from the measurement the controller
//             sees (ref_R, ref_p, ref_v, ref_a: the last step's).
// The loop never decides anything the Python loop decides differently: whatever is not a plain
// step (the first step of a phase, the capture itself, a bad measurement, an unbounded command)
// returns to Python before anything of that step is applied, with the QPs'
// warm starts and counters as they were, and the Python loop takes that step.
//
// MjData is reached only through numpy views of its arrays and the two struct addresses the
// bindings expose (mujoco.MjModel._address): no MuJoCo header or library is compiled in.

#pragma once

#ifdef ORBITGRASP_WITH_DAQP

#include "core.hpp"
#include "qp.hpp"
#include "robust_set.hpp"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <limits>
#include <memory>

namespace orbitgrasp {

namespace py = pybind11;

// plants/mujoco.py SATURATION_RTOL: the relative cut of a command component that is a saturation
constexpr double kSaturationRtol = 1e-9;

using MjFn = void (*)(const void*, void*);
using MjSkipFn = void (*)(const void*, void*, int, int);
using MjRKFn = void (*)(const void*, void*, int);
using MjDistFn = double (*)(const void*, const void*, int, int, double, double*);
using MjObjVelFn = void (*)(const void*, const void*, int, int, double*, int);
using DArray = py::array_t<double, py::array::c_style>;
using Mat3R = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;

enum LoopStatus { LOOP_DONE = 0, LOOP_PYTHON = 1, LOOP_DIVERGED = 2, LOOP_BEFORE_PLANT = 3, LOOP_EVENT = 4 };

class Loop {
 public:
  // plant: dict of numpy views of MjData's arrays (qpos, qvel, qfrc_applied, qfrc_constraint,
  // xmat, xpos, site_xmat, site_xpos), indices (base_id, client_id, ee_site, client_qpos,
  // client_dof, arm_qpos, arm_dof, wheel_qpos, wheel_dof, tau_dof), fixed limits
  // (joint_torque_limit, wheel_torque_limit, wheel_speed_limit), MuJoCo (model, data, forward,
  // forward_skip, runge_kutta, step: addresses; stage_vel, rk4, substeps).
  // ctrl: F_c_max (6, the force QP's limits), F_max (6, the peak ratios' scale), force_model
  // (0 full, 1 first-order, 2 robust, 3 robust-set: the core's client set), force_qp, torque_qp, max_generalized_force, x_prev_force
  // (6), x_prev_torque (r): the Python QPs' warm-start buffers, force_rows, torque_rows; with
  // sensors (SensorModel.active) also sensor_sigma (K), sensor_delay (rows, L), sensor_state
  // (int64: rows filled, block cursor), client_rate_scale, base_attitude_noise and
  // client_attitude_noise (bool: sigma > 0). Actuators that are not ideal
  // (actuation/nonideal.py CommandPath), each optional: actuator_lag_alpha with actuator_lag_tau
  // (n, the lag state, shared with Python), actuator_ripple_amplitude, actuator_ripple_periods,
  // actuator_ripple_phase (r), actuator_E_f, actuator_E_t (3x3).
  Loop(Core& core, const py::dict& plant, const py::dict& ctrl)
      : core_(core), n_(core.n_), r_(core.r_), N_(core.N_),
        fqp_(6, ctrl["force_rows"].cast<int>()), tqp_(std::max(core.r_, 1), ctrl["torque_rows"].cast<int>()) {
    auto arr = [&](const py::dict& d, const char* k) {
      DArray a = d[k].cast<DArray>();
      keep_.push_back(a);
      return a.mutable_data();
    };
    qpos_ = arr(plant, "qpos");
    qvel_ = arr(plant, "qvel");
    qfrc_applied_ = arr(plant, "qfrc_applied");
    qfrc_constraint_ = arr(plant, "qfrc_constraint");
    xmat_ = arr(plant, "xmat");
    xpos_ = arr(plant, "xpos");
    site_xmat_ = arr(plant, "site_xmat");
    site_xpos_ = arr(plant, "site_xpos");
    nq_ = static_cast<int>(plant["qpos"].cast<DArray>().size());
    nv_ = static_cast<int>(plant["qvel"].cast<DArray>().size());
    base_id_ = plant["base_id"].cast<int>();
    client_id_ = plant["client_id"].cast<int>();
    ee_site_ = plant["ee_site"].cast<int>();
    client_qpos_ = plant["client_qpos"].cast<int>();
    client_dof_ = plant["client_dof"].cast<int>();
    arm_qpos_ = plant["arm_qpos"].cast<std::vector<int>>();
    arm_dof_ = plant["arm_dof"].cast<std::vector<int>>();
    wheel_qpos_ = plant["wheel_qpos"].cast<std::vector<int>>();
    wheel_dof_ = plant["wheel_dof"].cast<std::vector<int>>();
    tau_dof_ = plant["tau_dof"].cast<std::vector<int>>();
    joint_limit_ = plant["joint_torque_limit"].cast<VectorXd>();
    wheel_limit_ = plant["wheel_torque_limit"].cast<VectorXd>();
    wheel_speed_limit_ = plant["wheel_speed_limit"].cast<VectorXd>();
    mj_model_ = reinterpret_cast<const void*>(plant["model"].cast<std::uintptr_t>());
    mj_data_ = reinterpret_cast<void*>(plant["data"].cast<std::uintptr_t>());
    mj_forward_ = reinterpret_cast<MjFn>(plant["forward"].cast<std::uintptr_t>());
    mj_step_ = reinterpret_cast<MjFn>(plant["step"].cast<std::uintptr_t>());
    mj_forward_skip_ = reinterpret_cast<MjSkipFn>(plant["forward_skip"].cast<std::uintptr_t>());
    mj_runge_kutta_ = reinterpret_cast<MjRKFn>(plant["runge_kutta"].cast<std::uintptr_t>());
    stage_vel_ = plant["stage_vel"].cast<int>();
    rk4_ = plant["rk4"].cast<bool>();
    substeps_ = plant["substeps"].cast<int>();
    // monitor (MujocoPlant.step): impulses, clearance, joint limits
    subtree_com_ = arr(plant, "subtree_com");
    geom_xpos_ = arr(plant, "geom_xpos");
    geom_rbound_ = plant["geom_rbound"].cast<VectorXd>();
    control_period_ = plant["control_period"].cast<double>();
    mj_geom_distance_ = reinterpret_cast<MjDistFn>(plant["geom_distance"].cast<std::uintptr_t>());
    pairs_ = plant["pairs"].cast<std::vector<int>>();
    distmax_ = plant["distmax"].cast<double>();
    joint_lower_ = plant["joint_lower"].cast<VectorXd>();
    joint_upper_ = plant["joint_upper"].cast<VectorXd>();
    monitor_clearance_ = plant["monitor_clearance"].cast<bool>();
    // the grasp pair's exemption (MujocoPlant.update_grasp_exemption)
    grasp_site_ = plant["grasp_site"].cast<int>();
    grasp_pair_ = plant["grasp_pairs"].cast<std::vector<int>>();
    grasp_envelope_ = plant["grasp_envelope"].cast<double>();
    grasp_exempt_ = arr(plant, "grasp_exempt");
    handle_geom_ = plant["handle_geom"].cast<int>();
    handle_affinity_ = plant["handle_affinity"].cast<int>();
    tool_bit_ = plant["tool_bit"].cast<int>();
    {
      auto aff = plant["geom_conaffinity"].cast<py::array_t<std::int32_t, py::array::c_style>>();
      keep_.push_back(aff);
      geom_conaffinity_ = aff.mutable_data();
      if (handle_geom_ >= static_cast<int>(aff.size())) throw std::invalid_argument("loop: unknown handle geom");
    }
    mj_object_velocity_ = reinterpret_cast<MjObjVelFn>(plant["object_velocity"].cast<std::uintptr_t>());
    if (plant.contains("subtree_vel")) {  // the log rows inside a block (set_rows)
      mj_subtree_vel_ = reinterpret_cast<MjFn>(plant["subtree_vel"].cast<std::uintptr_t>());
      subtree_linvel_ = arr(plant, "subtree_linvel");
      subtree_angmom_ = arr(plant, "subtree_angmom");
      row_geoms_ = plant["distance_geoms"].cast<std::vector<int>>();
      if (row_geoms_.size() != 2) throw std::invalid_argument("loop: distance_geoms is not a pair");
    }
    if (grasp_pair_.size() * 2 != pairs_.size()) throw std::invalid_argument("loop: grasp pair flags of the wrong size");
    limit_steps_.setZero(n_);
    limit_first_.setConstant(n_, -1.0);
    limit_side_.setZero(n_);
    lower_bound_.resize(pairs_.size() / 2);
    order_.resize(pairs_.size() / 2);
    for (int g : pairs_)
      if (g < 0 || g >= geom_rbound_.size()) throw std::invalid_argument("loop: clearance pair of an unknown geom");
    if (pairs_.size() % 2 != 0 || joint_lower_.size() != n_ || joint_upper_.size() != n_)
      throw std::invalid_argument("loop: clearance pairs or joint limits of the wrong size");
    imp_f_.setZero();
    imp_tau_.setZero();
    imp_L_.setZero();
    imp_joint_.setZero(n_);
    imp_wheel_.setZero(r_);
    if (static_cast<int>(arm_qpos_.size()) != n_ || static_cast<int>(arm_dof_.size()) != n_ ||
        static_cast<int>(wheel_qpos_.size()) != r_ || static_cast<int>(wheel_dof_.size()) != r_ ||
        static_cast<int>(tau_dof_.size()) != 3 + n_ + r_ || joint_limit_.size() != n_ || wheel_limit_.size() != r_ ||
        wheel_speed_limit_.size() != r_)
      throw std::invalid_argument("loop: plant indices or limits do not match n and r");

    F_c_max_ = ctrl["F_c_max"].cast<Vec6>();
    F_max_ = ctrl["F_max"].cast<Vec6>();
    force_model_ = ctrl["force_model"].cast<int>();
    force_qp_on_ = ctrl["force_qp"].cast<bool>();
    torque_qp_on_ = ctrl["torque_qp"].cast<bool>() && r_ > 0;
    max_gen_force_ = ctrl["max_generalized_force"].cast<double>();
    x_prev_f_ = arr(ctrl, "x_prev_force");
    x_prev_t_ = r_ > 0 ? arr(ctrl, "x_prev_torque") : nullptr;
    if (ctrl.contains("actuator_lag_alpha")) {
      lag_alpha_ = ctrl["actuator_lag_alpha"].cast<double>();
      lag_tau_ = arr(ctrl, "actuator_lag_tau");
      if (ctrl["actuator_lag_tau"].cast<DArray>().size() != n_) throw std::invalid_argument("loop: actuator_lag_tau is not n long");
    }
    if (ctrl.contains("actuator_ripple_phase")) {
      ripple_amp_ = ctrl["actuator_ripple_amplitude"].cast<double>();
      ripple_periods_ = ctrl["actuator_ripple_periods"].cast<double>();
      ripple_phase_ = ctrl["actuator_ripple_phase"].cast<VectorXd>();
      if (ripple_phase_.size() != r_) throw std::invalid_argument("loop: actuator_ripple_phase is not r long");
    }
    if (ctrl.contains("actuator_E_f")) {
      thruster_error_ = true;
      E_f_ = ctrl["actuator_E_f"].cast<Eigen::Matrix3d>();
      E_t_ = ctrl["actuator_E_t"].cast<Eigen::Matrix3d>();
    }
    if (r_ > 0 && ctrl.contains("x_prev_fallback")) {  // TorqueRedistributionQP._best_effort's QP
      fallback_rows_ = ctrl["fallback_rows"].cast<int>();
      wheel_rows_ = ctrl["wheel_rows"].cast<int>();
      if (fallback_rows_ > 0) {
        x_prev_fb_ = arr(ctrl, "x_prev_fallback");
        fbqp_ = std::make_unique<DaqpQP>(r_, fallback_rows_);
        if (wheel_rows_ > 0 && wheel_rows_ < fallback_rows_) fb2qp_ = std::make_unique<DaqpQP>(r_, wheel_rows_);
      }
      fallback_on_ = true;
    }
    if (ctrl.contains("sensor_sigma")) {
      sensors_ = true;
      sigma_ = ctrl["sensor_sigma"].cast<VectorXd>();
      delay_ = arr(ctrl, "sensor_delay");
      auto st = ctrl["sensor_state"].cast<py::array_t<std::int64_t, py::array::c_style>>();
      keep_.push_back(st);
      sensor_state_ = st.mutable_data();
      delay_rows_ = static_cast<int>(ctrl["sensor_delay"].cast<DArray>().shape(0));
      rate_scale_ = ctrl["client_rate_scale"].cast<double>();
      att_base_ = ctrl["base_attitude_noise"].cast<bool>();
      att_client_ = ctrl["client_attitude_noise"].cast<bool>();
      K_ = 30 + 2 * n_ + r_;
      L_ = 34 + 2 * n_ + 2 * r_;
      if (sigma_.size() != K_ || ctrl["sensor_delay"].cast<DArray>().size() != static_cast<py::ssize_t>(delay_rows_) * L_)
        throw std::invalid_argument("loop: sensor arrays do not match n and r");
      row_.setZero(L_);
      saved_delay_.resize(static_cast<size_t>(delay_rows_) * L_);
    }
    q_.setZero(7 + n_ + r_);
    v_.setZero(N_);
    G_.setZero(N_);
    applied_.setZero(N_);
    limit_.setZero(N_);
    wrench_.setZero();
    F_e_.setZero();
    peaks_.setZero();
  }

  // Up to `count` steps with references row i of the arrays (or row 0 for all when they have one
  // row): R_e (k, 3, 3), p_e (k, 3), v_e, a_e (k, 6), q_n, dq_n, ddq_n (k, n). With `before_plant`
  // the last step stops before its plant step (LOOP_BEFORE_PLANT: the caller logs it, then steps
  // the plant). Returns (steps done, status); with LOOP_PYTHON step number `done` is the caller's.
  py::tuple run(int count, bool post, const DArray& R_e, const DArray& p_e, const DArray& v_e, const DArray& a_e,
                const DArray& q_n, const DArray& dq_n, const DArray& ddq_n, const Eigen::Vector3d& tau_b_max,
                const Eigen::Vector3d& force_limit, const Eigen::Vector3d& torque_limit, bool before_plant,
                const DArray& times, const DArray& normals, bool window) {
    const int rows = static_cast<int>(R_e.shape(0));
    if (rows < 1 || (rows != 1 && rows < count) || p_e.shape(0) != rows || v_e.shape(0) != rows ||
        a_e.shape(0) != rows || q_n.shape(0) != rows || dq_n.shape(0) != rows || ddq_n.shape(0) != rows ||
        R_e.size() != 9 * rows || p_e.size() != 3 * rows || v_e.size() != 6 * rows || a_e.size() != 6 * rows ||
        q_n.size() != n_ * rows || dq_n.size() != n_ * rows || ddq_n.size() != n_ * rows)
      throw std::invalid_argument("loop.run: reference arrays of the wrong shape");
    if (sensors_ && (times.size() < count || normals.ndim() != 2 || normals.shape(1) != K_ ||
                     normals.shape(0) < sensor_state_[1] + count))
      throw std::invalid_argument("loop.run: sensor times or normals of the wrong shape (SensorModel.reserve)");
    if (window && (!window_set_ || post || times.size() < count))
      throw std::invalid_argument("loop.run: a capture window without set_window, after the grasp or without times");
    if (!row_steps_.empty() && (times.size() < count || row_steps_.back() >= count || mj_subtree_vel_ == nullptr))
      throw std::invalid_argument("loop.run: log rows (set_rows) without times, beyond count or without their sources");
    if (flight_ && (!sensors_ || times.size() < count || (!gyro_steps_.empty() && gyro_steps_.back() >= count)))
      throw std::invalid_argument("loop.run: flight sensing (set_flight) without sensors, times or with gyro steps beyond count");
    flight_taken_t_.clear();
    flight_taken_w_.clear();
    const double* tm = times.size() >= count ? times.data() : nullptr;
    const double* zs = sensors_ ? normals.data() : nullptr;
    limit_ << force_limit, torque_limit, joint_limit_, wheel_limit_;
    const double *R = R_e.data(), *p = p_e.data(), *ve = v_e.data(), *ae = a_e.data();
    const double *qn = q_n.data(), *dqn = dq_n.data(), *ddqn = ddq_n.data();
    int done = 0, status = LOOP_DONE;
    post_ = post;
    {
      py::gil_scoped_release release;
      for (; done < count; ++done) {
        const int i = rows == 1 ? 0 : done;
        const auto t0 = Clock::now();
        if (window && tm[done] >= t_check_ && capture_due(tm[done])) {  // Python closes the latch or ends
          status = LOOP_PYTHON;
          break;
        }
        Matrix3d Rd = Eigen::Map<const Mat3R>(R + 9 * i);
        Vector3d pd = Eigen::Map<const Vector3d>(p + 3 * i);
        Vec6 vd = Eigen::Map<const Vec6>(ve + 6 * i), ad = Eigen::Map<const Vec6>(ae + 6 * i);
        if (flight_) flight_before(done, tm[done], const_cast<double*>(zs) + K_ * sensor_state_[1]);
        if (sensors_) save_sensors();
        bool measured = measure(post, tm ? tm[done] : 0.0, sensors_ ? zs + K_ * sensor_state_[1] : nullptr);
        if (measured && flight_ && done < flight_client_rows_) measured = flight_client(done);
        ref_blended_ = measured && window && handover_T_ > 0 && t_meas_ > t_handover_;
        if (ref_blended_) handover(Rd, pd, vd, ad);
        if (window) {
          ref_R_ = Rd;
          ref_p_ = pd;
          ref_v_ = vd;
          ref_a_ = ad;
        }
        if (!measured ||
            !control(post, Rd, pd, vd, ad, Eigen::Map<const VectorXd>(qn + n_ * i, n_),
                     Eigen::Map<const VectorXd>(dqn + n_ * i, n_), Eigen::Map<const VectorXd>(ddqn + n_ * i, n_),
                     tau_b_max)) {
          if (sensors_) restore_sensors();  // Python takes this step: its measurement too
          if (flight_) flight_restore();
          status = LOOP_PYTHON;
          break;
        }
        apply();
        peaks(post, Rd);
        ++steps_;
        if (row_i_ < row_steps_.size() && row_steps_[row_i_] == done) {  // a log row (set_rows)
          write_row(tm[done], Rd, pd, vd, ad, qn + n_ * i, dqn + n_ * i, ddqn + n_ * i);
          ++row_i_;
        }
        const auto t1 = Clock::now();
        if (before_plant && done == count - 1) {
          ++done;
          status = LOOP_BEFORE_PLANT;
          time_step(post, t0, t1, t1);
          break;
        }
        const bool ok = plant_step();
        time_step(post, t0, t1, Clock::now());
        if (!ok) {
          ++done;
          status = LOOP_DIVERGED;
          break;
        }
        ++since_take_;
        if (monitor()) {
          ++done;
          status = LOOP_EVENT;
          break;
        }
      }
    }
    flight_ = false;  // (set_flight is for one run)
    row_steps_.clear();  // (set_rows too)
    row_i_ = 0;
    flight_client_rows_ = 0;
    return py::make_tuple(done, status);
  }

  // The plant step (and its monitor) of a step stopped with LOOP_BEFORE_PLANT, after the caller
  // logged it: LOOP_DONE, LOOP_DIVERGED or LOOP_EVENT (as run()).
  int plant_step_only() {
    py::gil_scoped_release release;
    if (!plant_step()) return LOOP_DIVERGED;
    ++since_take_;
    return monitor() ? LOOP_EVENT : LOOP_DONE;
  }

  // A plant stepped outside this loop (the Basilisk engine, plants/basilisk_mission.py): after a
  // step stopped with LOOP_BEFORE_PLANT, period_start() is plant_step()'s part before the step
  // (the first half of the impulses, at the state the period starts in); once the caller has put
  // the state at the period's end into MjData (and mj_forward), period_end() is its part after the
  // step (the second half, the monitor): LOOP_DONE or LOOP_EVENT. The monitor's results wait for
  // take(), as after run().
  void period_start() { impulse(false); }
  int period_end() {
    impulse(true);
    ++since_take_;
    return monitor() ? LOOP_EVENT : LOOP_DONE;
  }

  // The Basilisk engine's plain tick in one call (plants/basilisk_mission.py, the tick after a
  // held step): what BasiliskPlant.sync, period_end, run(1, before_plant) and period_start do
  // between them, then the command written to Basilisk's actuator payloads. set_basilisk: the
  // payload addresses (checked in Python against SWIG's path, plants/basilisk.py _InPlace): the
  // state message (its two Eigen columns qpos, qvel: data pointer and size each), the reactions'
  // constraint-force std::vector (begin, end), one address per double of the command
  // [f_b (3); tau_b (3); one per joint and wheel]; the circular reference orbit (r0, v0 at t = 0,
  // mean motion n; n = 0: no orbit) whose r_ref(t), v_ref(t) are taken off the base's and the
  // client's free joints (BasiliskPlant.reference_orbit, the same floats).
  void set_basilisk(std::uintptr_t state, std::uintptr_t forces, const std::vector<std::uintptr_t>& commands,
                    const Vector3d& r0, const Vector3d& v0, double n) {
    if (commands.size() != static_cast<size_t>(N_) || state == 0)
      throw std::invalid_argument("loop.set_basilisk: a state payload and one command address per generalized force");
    bsk_state_ = state;
    bsk_forces_ = forces;
    bsk_cmd_.clear();
    for (auto a : commands) bsk_cmd_.push_back(reinterpret_cast<double*>(a));
    bsk_r0_ = r0;
    bsk_v0_ = v0;
    bsk_n_ = n;
  }
  // Basilisk's state of time t into MjData (mj_forward), with `grasped` the client's block of
  // the constraint forces, the period's end; then the step (run's arguments, count 1, stopped
  // before its plant step), its period's start and its command into the payloads. Returns -1
  // (the payloads are not the sizes set: nothing done), LOOP_DIVERGED (the state is not finite:
  // nothing else done), LOOP_EVENT (period_end found an overlap: no step taken), LOOP_PYTHON
  // (the step declined: nothing applied) or LOOP_BEFORE_PLANT (the command written).
  int basilisk_tick(double t, bool grasped, bool post, const DArray& R_e, const DArray& p_e, const DArray& v_e,
                    const DArray& a_e, const DArray& q_n, const DArray& dq_n, const DArray& ddq_n,
                    const Eigen::Vector3d& tau_b_max, const Eigen::Vector3d& force_limit,
                    const Eigen::Vector3d& torque_limit, const DArray& times, const DArray& normals, bool window) {
    if (bsk_cmd_.empty()) throw std::invalid_argument("loop.basilisk_tick: set_basilisk first");
    const char* st = reinterpret_cast<const char*>(bsk_state_);
    const double* pq = *reinterpret_cast<const double* const*>(st);
    const double* pv = *reinterpret_cast<const double* const*>(st + 16);
    if (!pq || !pv || *reinterpret_cast<const std::int64_t*>(st + 8) != nq_ ||
        *reinterpret_cast<const std::int64_t*>(st + 24) != nv_)
      return -1;
    const double* fc = nullptr;
    if (grasped) {
      const char* fv = reinterpret_cast<const char*>(bsk_forces_);
      if (!fv) return -1;
      fc = *reinterpret_cast<const double* const*>(fv);
      const double* end = *reinterpret_cast<const double* const*>(fv + 8);
      if (!fc || end - fc != nv_) return -1;
    }
    std::copy(pq, pq + nq_, qpos_);
    std::copy(pv, pv + nv_, qvel_);
    if (bsk_n_ > 0) {  // into the free-falling frame W (BasiliskPlant.sync)
      const double c = std::cos(bsk_n_ * t), s = std::sin(bsk_n_ * t);
      for (int i = 0; i < 3; ++i) {
        const double r = bsk_r0_(i) * c + bsk_v0_(i) * (s / bsk_n_);
        const double v = bsk_v0_(i) * c - bsk_r0_(i) * (bsk_n_ * s);
        qpos_[i] -= r;
        qpos_[client_qpos_ + i] -= r;
        qvel_[i] -= v;
        qvel_[client_dof_ + i] -= v;
      }
    }
    if (!finite(qpos_, nq_) || !finite(qvel_, nv_)) return LOOP_DIVERGED;
    mj_forward_(mj_model_, mj_data_);
    if (grasped) std::copy(fc + client_dof_, fc + client_dof_ + 6, qfrc_constraint_ + client_dof_);
    if (period_end() == LOOP_EVENT) return LOOP_EVENT;
    py::tuple out = run(1, post, R_e, p_e, v_e, a_e, q_n, dq_n, ddq_n, tau_b_max, force_limit, torque_limit, true,
                        times, normals, window);
    const int status = out[1].cast<int>();
    if (status == LOOP_BEFORE_PLANT) {
      period_start();
      for (int i = 0; i < N_; ++i) *bsk_cmd_[i] = applied_(i);
    }
    return status;
  }

  // Peaks since the last call (position, orientation, joint, thruster torque, force ratio,
  // torque ratio), counters (steps, force solves, force failures, torque solves), then the
  // monitor's: impulses (thruster force, thruster torque, angular about the system CoM: world
  // axes; joints; wheels), the smallest clearance (m; inf if not measured), its pair index
  // (-1) and the plant step after which it occurred (1 = the first since the last call); all
  // then zeroed.
  py::tuple take() {
    py::tuple out = py::make_tuple(peaks_(0), peaks_(1), peaks_(2), peaks_(3), peaks_(4), peaks_(5), steps_,
                                   force_solves_, force_failures_, torque_solves_, Eigen::Vector3d(imp_f_),
                                   Eigen::Vector3d(imp_tau_), Eigen::Vector3d(imp_L_), VectorXd(imp_joint_),
                                   VectorXd(imp_wheel_), min_clear_, min_pair_, min_step_, last_clear_,
                                   VectorXd(limit_steps_), VectorXd(limit_first_), VectorXd(limit_side_),
                                   torque_failures_);
    torque_failures_ = 0;
    limit_steps_.setZero();
    limit_first_.setConstant(-1.0);
    limit_side_.setZero();
    peaks_.setZero();
    steps_ = force_solves_ = force_failures_ = torque_solves_ = 0;
    imp_f_.setZero();
    imp_tau_.setZero();
    imp_L_.setZero();
    imp_joint_.setZero();
    imp_wheel_.setZero();
    min_clear_ = std::numeric_limits<double>::infinity();
    min_pair_ = -1;
    min_step_ = since_take_ = 0;
    return out;
  }

  // Log rows inside a block (issue 13: the block no longer ends at each log row), for the next
  // run() only: the steps of that run (0-based, increasing) whose row the loop writes once the
  // step's command is applied, before its plant step (the state mission._record reads there);
  // run() needs their times. A row holds what mission._record takes from the plant and the
  // controller, as raw values (every formula of the row stays in Python: CompiledLoop._row):
  // t, qpos, qvel, the base's and the client's xmat, the client's xpos, the end effector's
  // site_xpos and site_xmat, the client's qfrc_constraint (6), Gamma (N), applied (N),
  // saturated, F_e (6), force_ok, force_active, torque_ok, torque_active, the core's ee_position
  // (3), ee_rotation (9, row-major), q_err (n), F_e_nom (6), F_c_est (6), dx_e (3),
  // manipulability(), orientation_error(R_e), the step's reference R_e (9), p_e, v_e, a_e, q_n,
  // dq_n, ddq_n; then the peaks since the last row or take() (6), the impulses since then (3, 3,
  // 3, n, r; as take()'s), both zeroed, the last clearance, mj_subtreeVel's subtree_linvel and
  // subtree_angmom of body 0 and of the client (3 each), mj_geomDistance of distance_geoms (the
  // base and client boxes, distmax 50: MujocoPlant.base_client_distance), the base's xpos and
  // subtree_com of body 0 (MujocoPlant.lever: the on/off thrusters' impulse up to the row).
  void set_rows(const std::vector<int>& steps) {
    for (size_t k = 1; k < steps.size(); ++k)
      if (steps[k] <= steps[k - 1]) throw std::invalid_argument("loop.set_rows: steps not increasing");
    if (!steps.empty() && steps.front() < 0) throw std::invalid_argument("loop.set_rows: a negative step");
    row_steps_ = steps;
    row_i_ = 0;
    rows_.clear();
  }
  int row_width() const { return 1 + nq_ + nv_ + 9 + 9 + 3 + 3 + 9 + 6 + 2 * N_ + 1 + 6 + 4 + 3 + 9 + n_ + 6 + 6 + 3 + 2 +
                                 9 + 3 + 6 + 6 + 3 * n_ + 6 + 9 + n_ + r_ + 1 + 12 + 1 + 6; }
  // The rows the last run() wrote (m, row_width()).
  py::array_t<double> rows() const {
    const py::ssize_t w = row_width(), m = static_cast<py::ssize_t>(rows_.size()) / w;
    py::array_t<double> out({m, w});
    std::copy(rows_.begin(), rows_.end(), out.mutable_data());
    return out;
  }

  // The sum of the true grasp wrenches of the post-grasp steps run since the last call and their
  // number (sensing.identification.IdentificationFeed: the F/T sensor's mean over a sample
  // period); then zeroed.
  py::tuple take_wrench() {
    py::tuple out = py::make_tuple(Vec6(wrench_sum_), wrench_count_);
    wrench_sum_.setZero();
    wrench_count_ = 0;
    return out;
  }

  // The capture window of the approach (MissionLoop: capture checks from t_check on, the deadline,
  // the tolerances: position m, orientation rad, speed m/s, angular speed rad/s) and the hand-over
  // reference (UnifiedController.reference: from t_handover on, over T seconds; the client's
  // nominal inertia, the grasp frame in the client frame).
  void set_window(double t_check, double deadline, const Eigen::Vector4d& tol, double t_handover, double T,
                  const Matrix3d& inertia, const Matrix3d& R_grasp, const Vector3d& p_grasp) {
    t_check_ = t_check;
    deadline_ = deadline;
    tol_ = tol;
    t_handover_ = t_handover;
    handover_T_ = T;
    inertia_lu_ = inertia.partialPivLu();
    inertia_ = inertia;
    R_grasp_ = R_grasp;
    p_grasp_ = p_grasp;
    window_set_ = true;
  }

  // [sensors.flight] (sensing/feed.py, FlightSensorModel.loop_block), for the next run() only:
  // gyro_steps, the steps of that run (0-based, increasing) at which the gyro samples, with its
  // errors there (m, 3: GyroProcess.errors_ahead, rad/s); the attitude filter's mean (its time
  // t0, R_WB^, the bias estimate b, the held gyro sample w_m and its time t_w, NaN for none); the
  // normals' slots (6) of the held base errors (attitude, rate) and their current values; client
  // (k, 13): the client estimate the controller sees at the run's first k steps (position W,
  // quaternion x y z w, twist [v; w] C axes; FlightSensorModel.apply), (0, 13) for none. At a
  // gyro instant the loop does what FlightSensorModel._gyro_instant does (the rate is the true
  // base rate plus the error), and every step's row of normals gets the held errors.
  void set_flight(const std::vector<int>& gyro_steps, const DArray& errors, double t0, const Matrix3d& R,
                  const Vector3d& b, const Vector3d& w_m, double t_w, const std::vector<int>& slots, const Vec6& held,
                  const DArray& client) {
    if (!sensors_ || slots.size() != 6 || errors.ndim() != 2 || errors.shape(1) != 3 ||
        errors.shape(0) != static_cast<py::ssize_t>(gyro_steps.size()) || client.ndim() != 2 || client.shape(1) != 13)
      throw std::invalid_argument("loop.set_flight: sensors, 6 slots, errors (m, 3) for m gyro steps, client (k, 13)");
    for (int k : slots)
      if (k < 0 || k >= K_) throw std::invalid_argument("loop.set_flight: a slot outside the normals' row");
    for (size_t k = 0; k < gyro_steps.size(); ++k)
      if (gyro_steps[k] < 0 || (k > 0 && gyro_steps[k] <= gyro_steps[k - 1]))
        throw std::invalid_argument("loop.set_flight: gyro steps must be increasing and >= 0");
    gyro_steps_ = gyro_steps;
    gyro_err_.assign(errors.data(), errors.data() + errors.size());
    gi_ = 0;
    mean_t_ = t0;
    mean_R_ = R;
    mean_b_ = b;
    mean_w_ = w_m;
    mean_tw_ = t_w;
    std::copy(slots.begin(), slots.end(), held_slots_);
    held_ = held;
    flight_client_rows_ = static_cast<int>(client.shape(0));
    flight_client_.assign(client.data(), client.data() + client.size());
    flight_ = true;
  }
  // What the last run did at the gyro's instants: (times (m), rates (m, 3), the mean's time, R_WB^,
  // held sample and its time, the held errors (6)).
  py::tuple flight_taken() const {
    const py::ssize_t m = static_cast<py::ssize_t>(flight_taken_t_.size());
    py::array_t<double> t(m), w({m, static_cast<py::ssize_t>(3)});
    std::copy(flight_taken_t_.begin(), flight_taken_t_.end(), t.mutable_data());
    std::copy(flight_taken_w_.begin(), flight_taken_w_.end(), w.mutable_data());
    return py::make_tuple(t, w, mean_t_, mean_R_, mean_w_, mean_tw_, held_);
  }
  // The attitude filter's mean at a gyro sample w_m taken at t (sensing/feed.py
  // attitude_mean_at_gyro; AttitudeFilter._propagate without the covariance, then _apply's
  // trapezoid): R exp((w_old - b)(t - t0)), then R <- R exp((w_m - w_old)(t - t_w) / 2).
  static Matrix3d attitude_mean_at_gyro(double t0, const Matrix3d& R, const Vector3d& b, const Vector3d& w_old,
                                        double t_w, double t, const Vector3d& w_m) {
    Matrix3d out = t > t0 ? Matrix3d(R * exp3(Vector3d((w_old - b) * (t - t0)))) : R;
    if (!std::isnan(t_w) && t > t_w) out = out * exp3(Vector3d(0.5 * (t - t_w) * (w_m - w_old)));
    return out;
  }

  // Per-step timing of the next `capacity` steps (for benchmarks): rows (post-grasp 0/1, the
  // step up to the plant: measure, control, apply, peaks; the plant step), seconds.
  void record_timing(long capacity) {
    timing_.clear();
    timing_.reserve(3 * std::max(capacity, 0L));
    timing_capacity_ = std::max(capacity, 0L);
  }
  py::array_t<double> timing() const {
    const long k = static_cast<long>(timing_.size() / 3);
    py::array_t<double> out({k, 3L});
    std::copy(timing_.begin(), timing_.end(), out.mutable_data());
    return out;
  }

  // the last step's outcome (for the log row of a LOOP_BEFORE_PLANT step)
  Vec6 F_e_;
  VectorXd applied_;
  bool saturated_ = false, force_ok_ = true, force_active_ = false, torque_ok_ = true, torque_active_ = false;
  // the last step's reference in a capture window (blended: the hand-over applied)
  Matrix3d ref_R_ = Matrix3d::Identity();
  Vector3d ref_p_ = Vector3d::Zero();
  Vec6 ref_v_ = Vec6::Zero(), ref_a_ = Vec6::Zero();
  bool ref_blended_ = false;

 private:
  Core& core_;
  int n_, r_, N_;
  DaqpQP fqp_, tqp_;
  WorkingSetQP wsqp_{6, 1};  // robust-set (force model 3): the force QP by constraint generation
  std::vector<py::object> keep_;
  double *qpos_, *qvel_, *qfrc_applied_, *qfrc_constraint_, *xmat_, *xpos_, *site_xmat_, *site_xpos_;
  double *x_prev_f_, *x_prev_t_;
  int nq_, nv_, base_id_, client_id_, ee_site_, client_qpos_, client_dof_;
  std::vector<int> arm_qpos_, arm_dof_, wheel_qpos_, wheel_dof_, tau_dof_;
  VectorXd joint_limit_, wheel_limit_, wheel_speed_limit_, limit_;
  const void* mj_model_;
  void* mj_data_;
  MjFn mj_forward_, mj_step_;
  MjSkipFn mj_forward_skip_;
  MjRKFn mj_runge_kutta_;
  int stage_vel_, substeps_;
  bool rk4_;
  // monitor
  double *subtree_com_, *geom_xpos_;
  VectorXd geom_rbound_;
  std::vector<double> lower_bound_;
  std::vector<int> order_;
  double last_clear_ = std::numeric_limits<double>::infinity();
  double control_period_ = 0.0, distmax_ = 10.0;
  MjDistFn mj_geom_distance_;
  std::vector<int> pairs_;
  VectorXd joint_lower_, joint_upper_;
  bool monitor_clearance_ = true;
  // the grasp pair's exemption, the joint-limit hits since take(), the capture window
  int grasp_site_ = 0, handle_geom_ = -1, handle_affinity_ = 0, tool_bit_ = 0;
  std::vector<int> grasp_pair_;
  double grasp_envelope_ = 0.0;
  double* grasp_exempt_ = nullptr;
  std::int32_t* geom_conaffinity_ = nullptr;
  MjObjVelFn mj_object_velocity_ = nullptr;
  bool post_ = false;
  VectorXd limit_steps_, limit_first_, limit_side_;
  bool window_set_ = false;
  double t_check_ = 0.0, deadline_ = 0.0, t_handover_ = 0.0, handover_T_ = 0.0, t_meas_ = 0.0;
  Eigen::Vector4d tol_ = Eigen::Vector4d::Zero();
  Matrix3d inertia_ = Matrix3d::Identity(), R_grasp_ = Matrix3d::Identity();
  Eigen::PartialPivLU<Matrix3d> inertia_lu_;
  Vector3d p_grasp_ = Vector3d::Zero();
  Vector3d mc_p_ = Vector3d::Zero(), mc_v_ = Vector3d::Zero(), mc_w_ = Vector3d::Zero();  // measured client
  Eigen::Vector4d mc_q_ = Eigen::Vector4d(0, 0, 0, 1);  // x y z w
  Eigen::Vector3d imp_f_, imp_tau_, imp_L_;
  VectorXd imp_joint_, imp_wheel_;
  double min_clear_ = std::numeric_limits<double>::infinity();
  long min_pair_ = -1, min_step_ = 0, since_take_ = 0;
  Vec6 F_c_max_, F_max_;
  // actuators that are not ideal (command_path)
  double lag_alpha_ = 0.0, ripple_amp_ = 0.0, ripple_periods_ = 0.0;
  double* lag_tau_ = nullptr;
  VectorXd ripple_phase_;
  bool thruster_error_ = false;
  Eigen::Matrix3d E_f_, E_t_;
  int force_model_;
  bool force_qp_on_, torque_qp_on_;
  double max_gen_force_;
  VectorXd q_, v_, G_;
  Vec6 wrench_;  // the true grasp wrench (the peaks), MujocoPlant.interface_wrench
  Vec6 wrench_sum_ = Vec6::Zero();  // its sum over the post-grasp steps since take_wrench
  long wrench_count_ = 0;
  Mat3R R_base_;
  // sensors (SensorModel): sigma per standard-normal slot, the delay buffer and its state
  bool sensors_ = false, att_base_ = false, att_client_ = false;
  VectorXd sigma_, row_;
  double* delay_ = nullptr;
  std::int64_t* sensor_state_ = nullptr;
  int delay_rows_ = 0, K_ = 0, L_ = 0;
  // the Basilisk engine's payloads (set_basilisk)
  std::uintptr_t bsk_state_ = 0, bsk_forces_ = 0;
  std::vector<double*> bsk_cmd_;
  Vector3d bsk_r0_ = Vector3d::Zero(), bsk_v0_ = Vector3d::Zero();
  double bsk_n_ = 0.0;
  double rate_scale_ = 1.0;
  std::vector<double> saved_delay_;
  std::int64_t saved_state_[2] = {0, 0};
  Eigen::Matrix<double, 6, 1> peaks_;
  long steps_ = 0, force_solves_ = 0, force_failures_ = 0, torque_solves_ = 0, torque_failures_ = 0;
  // the torque QP's fallback (TorqueRedistributionQP._best_effort): its QP with the Python one's
  // warm start, and the one without the wheel-speed rows (cold started, as Python makes it anew)
  bool fallback_on_ = false;
  int fallback_rows_ = 0, wheel_rows_ = 0;
  double* x_prev_fb_ = nullptr;
  std::unique_ptr<DaqpQP> fbqp_, fb2qp_;

  // [sensors.flight] (set_flight): the gyro's instants of this run, the attitude filter's mean,
  // the held base errors, the client estimate rows; saved before each step (a declined step
  // undoes its gyro sample)
  bool flight_ = false;
  std::vector<int> gyro_steps_;
  std::vector<double> gyro_err_, flight_client_, flight_taken_t_, flight_taken_w_;
  size_t gi_ = 0;
  int flight_client_rows_ = 0, held_slots_[6] = {0, 0, 0, 0, 0, 0};
  double mean_t_ = 0.0, mean_tw_ = 0.0;
  Matrix3d mean_R_ = Matrix3d::Identity();
  Vector3d mean_b_ = Vector3d::Zero(), mean_w_ = Vector3d::Zero();
  Vec6 held_ = Vec6::Zero();
  struct FlightSaved {
    size_t gi;
    double t, tw;
    Matrix3d R;
    Vector3d w;
    Vec6 held;
  } flight_saved_{};

  // before step `step` at plant time t: its gyro sample (FlightSensorModel._gyro_instant and the
  // held errors of FlightSensorModel.sync), then the held errors into its row of normals
  void flight_before(int step, double t, double* row) {
    flight_saved_ = FlightSaved{gi_, mean_t_, mean_tw_, mean_R_, mean_w_, held_};
    if (gi_ < gyro_steps_.size() && gyro_steps_[gi_] == step) {
      const Vector3d w_true = Eigen::Map<const Vector3d>(qvel_ + 3);  // B axes (MujocoPlant.measure)
      const Vector3d w_m = w_true + Eigen::Map<const Vector3d>(gyro_err_.data() + 3 * gi_);
      mean_R_ = attitude_mean_at_gyro(mean_t_, mean_R_, mean_b_, mean_w_, mean_tw_, t, w_m);
      mean_t_ = mean_tw_ = t;
      mean_w_ = w_m;
      const Matrix3d Rb = Eigen::Map<const Mat3R>(xmat_ + 9 * base_id_);
      held_.head<3>() = log3(Matrix3d(mean_R_ * Rb.transpose()));
      held_.tail<3>() = (w_m - mean_b_) - w_true;
      flight_taken_t_.push_back(t);
      for (int k = 0; k < 3; ++k) flight_taken_w_.push_back(w_m(k));
      ++gi_;
    }
    for (int k = 0; k < 6; ++k) row[held_slots_[k]] = held_(k);
  }
  void flight_restore() {
    if (flight_saved_.gi != gi_) {  // the declined step's gyro sample: Python takes it
      flight_taken_t_.pop_back();
      for (int k = 0; k < 3; ++k) flight_taken_w_.pop_back();
    }
    gi_ = flight_saved_.gi;
    mean_t_ = flight_saved_.t;
    mean_tw_ = flight_saved_.tw;
    mean_R_ = flight_saved_.R;
    mean_w_ = flight_saved_.w;
    held_ = flight_saved_.held;
  }
  // the client the controller sees at step `step`: the estimate's row (the hand-over reads it)
  bool flight_client(int step) {
    const double* c = flight_client_.data() + 13 * step;
    if (!finite(c, 13)) return false;
    mc_p_ = Eigen::Map<const Vector3d>(c);
    mc_q_ = Eigen::Map<const Eigen::Vector4d>(c + 3);
    mc_v_ = Eigen::Map<const Vector3d>(c + 7);
    mc_w_ = Eigen::Map<const Vector3d>(c + 10);
    return std::abs(mc_q_.norm() - 1.0) <= 1e-6;
  }

  // the log rows inside a block (set_rows)
  std::vector<int> row_steps_, row_geoms_;
  size_t row_i_ = 0;
  std::vector<double> rows_;
  MjFn mj_subtree_vel_ = nullptr;
  double *subtree_linvel_ = nullptr, *subtree_angmom_ = nullptr;
  void write_row(double t, const Matrix3d& R_d, const Vector3d& p_d, const Vec6& v_d, const Vec6& a_d, const double* qn,
                 const double* dqn, const double* ddqn) {
    const Core& c = core_;
    auto put = [&](const double* x, int k) { rows_.insert(rows_.end(), x, x + k); };
    auto put1 = [&](double x) { rows_.push_back(x); };
    const size_t start = rows_.size();
    put1(t);
    put(qpos_, nq_);
    put(qvel_, nv_);
    put(xmat_ + 9 * base_id_, 9);
    put(xmat_ + 9 * client_id_, 9);
    put(xpos_ + 3 * client_id_, 3);
    put(site_xpos_ + 3 * ee_site_, 3);
    put(site_xmat_ + 9 * ee_site_, 9);
    put(qfrc_constraint_ + client_dof_, 6);
    put(G_.data(), N_);
    put(applied_.data(), N_);
    put1(saturated_ ? 1.0 : 0.0);
    put(F_e_.data(), 6);
    for (bool b : {force_ok_, force_active_, torque_ok_, torque_active_}) put1(b ? 1.0 : 0.0);
    const Mat3R ee_R = c.ts_.R, Rd = R_d;
    put(c.ts_.p.data(), 3);
    put(ee_R.data(), 9);
    put(c.q_err.data(), n_);
    put(c.F_e_nom.data(), 6);
    put(c.F_c_est.data(), 6);
    put(c.dx_e.data(), 3);
    put1(c.manipulability());
    put1(c.orientation_error(R_d));
    put(Rd.data(), 9);
    put(p_d.data(), 3);
    put(v_d.data(), 6);
    put(a_d.data(), 6);
    put(qn, n_);
    put(dqn, n_);
    put(ddqn, n_);
    put(peaks_.data(), 6);
    peaks_.setZero();
    put(imp_f_.data(), 3);
    put(imp_tau_.data(), 3);
    put(imp_L_.data(), 3);
    put(imp_joint_.data(), n_);
    put(imp_wheel_.data(), r_);
    imp_f_.setZero();
    imp_tau_.setZero();
    imp_L_.setZero();
    imp_joint_.setZero();
    imp_wheel_.setZero();
    put1(last_clear_);
    mj_subtree_vel_(mj_model_, mj_data_);
    put(subtree_linvel_, 3);
    put(subtree_angmom_, 3);
    put(subtree_linvel_ + 3 * client_id_, 3);
    put(subtree_angmom_ + 3 * client_id_, 3);
    put1(mj_geom_distance_(mj_model_, mj_data_, row_geoms_[0], row_geoms_[1], 50.0, nullptr));
    put(xpos_ + 3 * base_id_, 3);
    put(subtree_com_, 3);
    if (rows_.size() - start != static_cast<size_t>(row_width())) throw std::logic_error("loop: row width");
  }

  using Clock = std::chrono::steady_clock;
  std::vector<double> timing_;
  long timing_capacity_ = 0;

  void time_step(bool post, Clock::time_point t0, Clock::time_point t1, Clock::time_point t2) {
    if (static_cast<long>(timing_.size()) >= 3 * timing_capacity_) return;
    timing_.push_back(post ? 1.0 : 0.0);
    timing_.push_back(std::chrono::duration<double>(t1 - t0).count());
    timing_.push_back(std::chrono::duration<double>(t2 - t1).count());
  }

  static bool finite(const double* x, int k) {
    for (int i = 0; i < k; ++i)
      if (!std::isfinite(x[i])) return false;
    return true;
  }

  void save_sensors() {
    std::copy(delay_, delay_ + saved_delay_.size(), saved_delay_.begin());
    saved_state_[0] = sensor_state_[0];
    saved_state_[1] = sensor_state_[1];
  }
  void restore_sensors() {
    std::copy(saved_delay_.begin(), saved_delay_.end(), delay_);
    sensor_state_[0] = saved_state_[0];
    sensor_state_[1] = saved_state_[1];
  }

  // spatial.exp_so3 (pinocchio::exp3, the same formula and Taylor threshold)
  static Matrix3d exp3(const Vector3d& v) {
    const double eps = std::numeric_limits<double>::epsilon();
    const double t2 = v.squaredNorm() + eps * eps, t = std::sqrt(t2);
    const double st = std::sin(t), ct0 = std::cos(t);
    const bool big = t > std::pow(eps, 1.0 / 4.0);
    const double a_vxvx = big ? (1 - ct0) / t2 : 0.5 - t2 / 24, a_vx = big ? st / t : 1 - t2 / 6;
    Matrix3d res = a_vxvx * v * v.transpose();
    res(0, 1) -= a_vx * v[2];
    res(1, 0) += a_vx * v[2];
    res(0, 2) += a_vx * v[1];
    res(2, 0) -= a_vx * v[1];
    res(1, 2) -= a_vx * v[0];
    res(2, 1) += a_vx * v[0];
    res.diagonal().array() += big ? ct0 : 1 - t2 / 2;
    return res;
  }
  // SensorModel.apply's attitude noise: R <- exp(S(phi)) R, then quat_xyzw_from_rotation (w >= 0)
  static void noisy_quat(double* q, const Vector3d& phi) {
    const Matrix3d R = Eigen::Quaterniond(q[3], q[0], q[1], q[2]).normalized().toRotationMatrix();
    Eigen::Vector4d c = Eigen::Quaterniond(Matrix3d(exp3(phi) * R)).coeffs();
    if (c(3) < 0) c = -c;
    for (int k = 0; k < 4; ++k) q[k] = c(k);
  }

  // MujocoPlant.measure (+ SensorModel.apply with sensors) + UnifiedController._checked_state:
  // false if the Python path must decide (not finite, not a unit quaternion).
  bool measure(bool post, double t, const double* z) {
    const int n = n_, r = r_;
    R_base_ = Eigen::Map<const Mat3R>(xmat_ + 9 * base_id_);
    const double* qb = qpos_ + 3;  // w x y z
    const double nb = std::sqrt(qb[0] * qb[0] + qb[1] * qb[1] + qb[2] * qb[2] + qb[3] * qb[3]);
    q_.head<3>() = Eigen::Map<const Vector3d>(qpos_);
    q_(3) = qb[1] / nb;
    q_(4) = qb[2] / nb;
    q_(5) = qb[3] / nb;
    q_(6) = qb[0] / nb;
    for (int j = 0; j < n; ++j) q_(7 + j) = qpos_[arm_qpos_[j]];
    for (int j = 0; j < r; ++j) q_(7 + n + j) = qpos_[wheel_qpos_[j]];
    v_.head<3>() = R_base_.transpose() * Eigen::Map<const Vector3d>(qvel_);
    v_.segment<3>(3) = Eigen::Map<const Vector3d>(qvel_ + 3);
    for (int j = 0; j < n; ++j) v_(6 + j) = qvel_[arm_dof_[j]];
    for (int j = 0; j < r; ++j) v_(6 + n + j) = qvel_[wheel_dof_[j]];
    // the client's measured state: checked as the Python path checks it (the law does not use it)
    const double* qc = qpos_ + client_qpos_ + 3;
    const double nc = std::sqrt(qc[0] * qc[0] + qc[1] * qc[1] + qc[2] * qc[2] + qc[3] * qc[3]);
    const Matrix3d Rc = Eigen::Map<const Mat3R>(xmat_ + 9 * client_id_);
    const Vector3d vc = Rc.transpose() * Eigen::Map<const Vector3d>(qvel_ + client_dof_);
    wrench_.setZero();
    if (post) {  // MujocoPlant.interface_wrench
      const Vector3d f = Eigen::Map<const Vector3d>(qfrc_constraint_ + client_dof_);
      const Vector3d tau = Rc * Eigen::Map<const Vector3d>(qfrc_constraint_ + client_dof_ + 3);
      const Vector3d pc = Eigen::Map<const Vector3d>(xpos_ + 3 * client_id_);
      const Vector3d pe = Eigen::Map<const Vector3d>(site_xpos_ + 3 * ee_site_);
      const Matrix3d Re = Eigen::Map<const Mat3R>(site_xmat_ + 9 * ee_site_);
      const Vector3d tau_e = tau + (pc - pe).cross(f);
      wrench_ << -(Re.transpose() * f), -(Re.transpose() * tau_e);
    }
    if (sensors_) return sensed(post, t, z, qc, nc, vc);
    t_meas_ = t;  // the measured client, as MujocoPlant.measure gives it (the hand-over reference)
    mc_p_ = Eigen::Map<const Vector3d>(qpos_ + client_qpos_);
    mc_q_ << qc[1] / nc, qc[2] / nc, qc[3] / nc, qc[0] / nc;
    mc_v_ = vc;
    mc_w_ = Eigen::Map<const Vector3d>(qvel_ + client_dof_ + 3);
    if (!(q_.allFinite() && v_.allFinite() && std::isfinite(nc) && vc.allFinite() && finite(qpos_ + client_qpos_, 3) &&
          finite(qvel_ + client_dof_ + 3, 3) && wrench_.allFinite()))
      return false;
    const double nq_b = q_.segment<4>(3).norm();
    double nq_c = 0.0;
    for (int k = 0; k < 4; ++k) nq_c += (qc[k] / nc) * (qc[k] / nc);
    return std::abs(nq_b - 1.0) <= 1e-6 && std::abs(std::sqrt(nq_c) - 1.0) <= 1e-6;
  }

  // SensorModel.apply on the true measurement (q_, v_, the client's, wrench_), its row of the
  // delay buffer (sensors.ROW_FIELDS), then the oldest row as (q_, v_), checked.
  bool sensed(bool post, double t, const double* z, const double* qc, double nc, const Vector3d& vc) {
    const int n = n_, r = r_;
    double* w = row_.data();
    const double* zz = z;
    auto noise = [&](int k) { return sigma_(zz - z + k) * zz[k]; };  // slot k of the current group
    auto next = [&](int k) { zz += k; };
    // t, grasped, base position, base quaternion (x y z w), base twist
    w[0] = t;
    w[1] = post ? 1.0 : 0.0;
    double* x = w + 2;
    for (int k = 0; k < 3; ++k) x[k] = q_(k) + noise(k);
    next(3);
    for (int k = 0; k < 4; ++k) x[3 + k] = q_(3 + k);
    if (att_base_) noisy_quat(x + 3, Vector3d(noise(0), noise(1), noise(2)));
    next(3);
    for (int k = 0; k < 3; ++k) x[7 + k] = v_(k) + noise(k);
    next(3);
    for (int k = 0; k < 3; ++k) x[10 + k] = v_(3 + k) + noise(k);
    next(3);
    x += 13;
    for (int j = 0; j < n; ++j) x[j] = q_(7 + j) + noise(j);  // joint positions
    next(n);
    for (int j = 0; j < n; ++j) x[n + j] = v_(6 + j) + noise(j);  // joint velocities
    next(n);
    for (int j = 0; j < r; ++j) x[2 * n + j] = v_(6 + n + j) + noise(j);  // wheel velocities
    next(r);
    for (int j = 0; j < r; ++j) x[2 * n + r + j] = q_(7 + n + j);  // wheel positions (no noise)
    x += 2 * n + 2 * r;
    for (int k = 0; k < 3; ++k) x[k] = qpos_[client_qpos_ + k] + noise(k);  // client position
    next(3);
    x[3] = qc[1] / nc;  // client quaternion x y z w
    x[4] = qc[2] / nc;
    x[5] = qc[3] / nc;
    x[6] = qc[0] / nc;
    if (att_client_) noisy_quat(x + 3, Vector3d(noise(0), noise(1), noise(2)));
    next(3);
    for (int k = 0; k < 3; ++k) x[7 + k] = vc(k) + noise(k);
    next(3);
    for (int k = 0; k < 3; ++k) x[10 + k] = rate_scale_ * qvel_[client_dof_ + 3 + k] + noise(k);
    next(3);
    x += 13;
    for (int k = 0; k < 6; ++k) x[k] = wrench_(k) + (post ? noise(k) : 0.0);  // (the wrench: after the grasp)
    ++sensor_state_[1];
    // the delay buffer: append; the controller sees the oldest row
    std::int64_t& filled = sensor_state_[0];
    if (filled < delay_rows_) {
      std::copy(w, w + L_, delay_ + L_ * filled);
      ++filled;
    } else {
      std::copy(delay_ + L_, delay_ + L_ * delay_rows_, delay_);
      std::copy(w, w + L_, delay_ + L_ * (delay_rows_ - 1));
    }
    const double* o = delay_;
    q_.head<3>() = Eigen::Map<const Vector3d>(o + 2);
    q_.segment<4>(3) = Eigen::Map<const Eigen::Vector4d>(o + 5);
    v_.head<6>() = Eigen::Map<const Vec6>(o + 9);
    for (int j = 0; j < n; ++j) q_(7 + j) = o[15 + j];
    for (int j = 0; j < n; ++j) v_(6 + j) = o[15 + n + j];
    for (int j = 0; j < r; ++j) v_(6 + n + j) = o[15 + 2 * n + j];
    for (int j = 0; j < r; ++j) q_(7 + n + j) = o[15 + 2 * n + r + j];
    const double* c = o + 15 + 2 * n + 2 * r;  // client position 3, quaternion 4, twist 6; wrench 6
    if (!(q_.allFinite() && v_.allFinite() && finite(c, 19) && std::isfinite(o[0]))) return false;
    t_meas_ = o[0];  // what the controller sees of the client (the hand-over reference)
    mc_p_ = Eigen::Map<const Vector3d>(c);
    mc_q_ = Eigen::Map<const Eigen::Vector4d>(c + 3);
    mc_v_ = Eigen::Map<const Vector3d>(c + 7);
    mc_w_ = Eigen::Map<const Vector3d>(c + 10);
    const double nq_b = q_.segment<4>(3).norm();
    const double nq_c = std::sqrt(c[3] * c[3] + c[4] * c[4] + c[5] * c[5] + c[6] * c[6]);
    return std::abs(nq_b - 1.0) <= 1e-6 && std::abs(nq_c - 1.0) <= 1e-6;
  }

  // UnifiedController._step_compiled and step()'s guard; false (nothing kept) if Python must
  // take the step: the torque QP failed (its fallback is Python's), |Gamma| unbounded, or an
  // exception.
  bool control(bool post, const Matrix3d& R_d, const Vector3d& p_d, const Vec6& v_d, const Vec6& a_d,
               const VectorXd& qn, const VectorXd& dqn, const VectorXd& ddqn, const Eigen::Vector3d& tau_b_max) {
    Core& c = core_;
    const int r = r_;
    Vec6 xf_saved = Eigen::Map<const Vec6>(x_prev_f_);
    VectorXd xt_saved = r ? VectorXd(Eigen::Map<const VectorXd>(x_prev_t_, r)) : VectorXd();
    auto restore = [&]() {
      std::copy(xf_saved.data(), xf_saved.data() + 6, x_prev_f_);
      if (r) std::copy(xt_saved.data(), xt_saved.data() + r, x_prev_t_);
      return false;
    };
    try {
      c.nominal(q_, v_, post, R_d, p_d, v_d, a_d, qn, dqn, ddqn);
      F_e_ = c.F_e_nom;
      force_ok_ = true;
      force_active_ = false;
      int fs = 0, ff = 0, tf = 0;
      if (post && force_qp_on_) {  // steps 5-7, eqs. (19)-(22): ForceLimitQP.solve_problem
        const bool ws = force_model_ == 3;  // robust-set: ForceLimitQP.solve_on_core, as in Python
        if (ws) {  // (rows client by client: robust_set.hpp)
          if (6 * c.set_size() + 1 != wsqp_.nc()) wsqp_ = WorkingSetQP(6, 6 * c.set_size() + 1);
        } else {
          c.force_problem(F_c_max_, force_model_);
          if (c.fC.rows() != fqp_.nc()) fqp_ = DaqpQP(6, static_cast<int>(c.fC.rows()));
        }
        ++fs;
        Vec6 xs;
        bool act = false;
        if (!(ws ? robust_set_solve(c, wsqp_, F_c_max_, x_prev_f_, &xs, &act) : fqp_.solve(c.fH, c.fg, c.fC, c.fl, c.fu, x_prev_f_))) {
          ++ff;
          force_ok_ = false;
        } else {
          if (ws) F_e_ = xs;
          else F_e_ = fqp_.x();
          force_active_ = ws ? act : c.force_active(F_e_, F_c_max_);
        }
      }
      VectorXd F_r = c.Fp.tail(r);
      c.torque_problem(F_e_, tau_b_max);
      torque_ok_ = true;
      torque_active_ = false;
      if (torque_qp_on_) {  // step 8, eqs. (23)-(25): TorqueRedistributionQP.solve_problem
        if (c.tC.rows() != tqp_.nc()) throw std::logic_error("torque QP size");
        if (tqp_.solve(c.tH, c.tg, c.tC, c.tl, c.tu, x_prev_t_)) {
          const VectorXd& y = tqp_.x();
          const Vector3d tau_b = c.Gamma_bar.segment<3>(3) + c.Bt * y;
          for (int k = 0; k < 3; ++k) torque_active_ = torque_active_ || std::abs(tau_b(k)) >= tau_b_max(k) * (1 - 1e-6);
          F_r = c.tV * y;
        } else {  // infeasible: the documented best effort (TorqueRedistributionQP.solve_problem)
          if (!fallback_on_) return restore();
          F_r = c.tV * best_effort(F_r);
          torque_ok_ = false;
          torque_active_ = true;
          ++tf;
        }
      }
      c.finish(F_r);  // step 9, eq. (16)
      G_ = c.Gamma;
      const double gmax = G_.cwiseAbs().maxCoeff();
      if (!(gmax <= max_gen_force_)) return restore();  // (false for NaN too)
      force_solves_ += fs;
      force_failures_ += ff;
      torque_solves_ += torque_qp_on_ ? 1 : 0;
      torque_failures_ += tf;
      return true;
    } catch (const std::exception&) {
      return restore();
    }
  }

  // TorqueRedistributionQP._best_effort: min |tau_b|^2 within the wheels' rows (motor torque, and
  // speed where given), i.e. the wheels take what they can and the thrusters the rest; without
  // the speed rows if even those conflict; the nominal F_r (in y: V^T F_r) if all fails. In the
  // variables y of the torque QP (tau_b = Gamma_bar_b + B_t y).
  VectorXd best_effort(const VectorXd& F_r_nominal) {
    const Core& c = core_;
    const int r = r_;
    QPMat H = c.Bt.transpose() * c.Bt;
    H.diagonal().array() += 1e-9 * (1.0 + H.diagonal().maxCoeff());  // TorqueRedistributionQP.TIKHONOV
    const VectorXd g = c.Bt.transpose() * Vector3d(c.Gamma_bar.segment<3>(3));
    const VectorXd y_nominal = c.tV.transpose() * F_r_nominal;
    if (fallback_rows_ == 0) {
      const VectorXd x = Eigen::MatrixXd(H).partialPivLu().solve(-g);
      return x.allFinite() ? x : y_nominal;
    }
    const int key = fallback_rows_;
    const QPMat C_w = c.tC.bottomRows(key);
    const VectorXd l_w = c.tl.tail(key), u_w = c.tu.tail(key);
    if (fbqp_->solve(H, g, C_w, l_w, u_w, x_prev_fb_)) return fbqp_->x();
    if (fb2qp_) {
      const int nw = wheel_rows_;
      VectorXd x0 = VectorXd::Zero(r);
      if (fb2qp_->solve(H, g, QPMat(C_w.topRows(nw)), VectorXd(l_w.head(nw)), VectorXd(u_w.head(nw)), x0.data()))
        return fb2qp_->x();
    }
    return y_nominal;
  }

  // MujocoPlant.apply
  void apply() {
    const int n = n_, r = r_;
    applied_ = G_.cwiseMax(-limit_).cwiseMin(limit_);
    for (int j = 0; j < r; ++j) {
      const double w = qvel_[wheel_dof_[j]];
      double& tr = applied_(6 + n + j);
      const auto sgn = [](double x) { return (x > 0) - (x < 0); };
      if (std::abs(w) >= wheel_speed_limit_(j) && sgn(tr) == sgn(w)) tr = 0.0;
    }
    // MujocoPlant.apply's rule: a component cut by more than SATURATION_RTOL of itself (at least 1)
    saturated_ = ((applied_ - G_).array().abs() > kSaturationRtol * G_.array().abs().max(1.0)).any();
    command_path();
    std::fill(qfrc_applied_, qfrc_applied_ + nv_, 0.0);
    Eigen::Map<Vector3d> f_base(qfrc_applied_);
    f_base = R_base_ * applied_.head<3>();
    for (int j = 0; j < 3 + n + r; ++j) qfrc_applied_[tau_dof_[j]] = applied_(3 + j);
  }

  // actuation/nonideal.py CommandPath.__call__: joint torque lag, wheel ripple, thruster error
  void command_path() {
    const int n = n_;
    if (lag_tau_ != nullptr) {
      for (int j = 0; j < n; ++j) {
        lag_tau_[j] = lag_tau_[j] + lag_alpha_ * (applied_(6 + j) - lag_tau_[j]);
        applied_(6 + j) = lag_tau_[j];
      }
    }
    if (ripple_phase_.size() > 0) {
      for (int j = 0; j < r_; ++j)
        applied_(6 + n + j) *= 1.0 + ripple_amp_ * std::sin(ripple_periods_ * qpos_[wheel_qpos_[j]] + ripple_phase_(j));
    }
    if (thruster_error_) {
      const Vector3d f = applied_.head<3>(), t = applied_.segment<3>(3);
      applied_.head<3>() = E_f_ * f;
      applied_.segment<3>(3) = E_t_ * t;
    }
  }

  // the Recorder's peak_* columns (mission.run_mission)
  void peaks(bool post, const Matrix3d& R_d) {
    const Core& c = core_;
    const Vec6& dx = c.dx_e;
    auto up = [&](int k, double x) {
      if (x > peaks_(k)) peaks_(k) = x;
    };
    up(0, std::sqrt(dx(0) * dx(0) + dx(1) * dx(1) + dx(2) * dx(2)));
    up(1, c.orientation_error(R_d));
    up(2, c.q_err.cwiseAbs().maxCoeff());
    up(3, applied_.segment<3>(3).cwiseAbs().maxCoeff());
    if (post) {
      const Vec6 ratio = wrench_.cwiseAbs().cwiseQuotient(F_max_);
      up(4, ratio.head<3>().maxCoeff());
      up(5, ratio.tail<3>().maxCoeff());
      wrench_sum_ += wrench_;  // (identification: the sum of the steps' true wrenches, take_wrench)
      ++wrench_count_;
    }
  }

  // spatial.rotation_angle: atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)
  static double rotation_angle(const Matrix3d& R) {
    const double x = R(2, 1) - R(1, 2), y = R(0, 2) - R(2, 0), z = R(1, 0) - R(0, 1);
    return std::atan2(0.5 * std::sqrt(x * x + y * y + z * z), 0.5 * (R(0, 0) + R(1, 1) + R(2, 2) - 1.0));
  }
  // spatial.log_so3 (pinocchio::log3 away from pi: theta / (2 sin theta) vee(R - R^T), its Taylor
  // series below eps^(1/3); near pi, Eigen's angle-axis)
  static Vector3d log3(const Matrix3d& R) {
    const double tr = std::min(3.0, std::max(-1.0, R.trace()));
    const double theta = std::acos((tr - 1.0) / 2.0);
    const double pi = 3.14159265358979323846;
    if (theta >= pi - 1e-2) {
      const Eigen::AngleAxisd aa(R);
      return aa.angle() * aa.axis();
    }
    const double eps3 = std::cbrt(std::numeric_limits<double>::epsilon());
    const double t = (theta > eps3 ? theta / std::sin(theta) : 1.0 + theta * theta / 6.0) / 2.0;
    return t * Vector3d(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  }

  // The capture window's check before a step at plant time t (mission.run_mission): true if Python
  // must take the step: MujocoPlant.capture_check within the tolerances (to 1e-9 of them, so that
  // Python decides every case near them) or past the deadline.
  bool capture_due(double t) {
    if (t > deadline_) return true;
    const Vector3d dp = Eigen::Map<const Vector3d>(site_xpos_ + 3 * ee_site_) -
                        Eigen::Map<const Vector3d>(site_xpos_ + 3 * grasp_site_);
    const Matrix3d Re = Eigen::Map<const Mat3R>(site_xmat_ + 9 * ee_site_);
    const Matrix3d Rg = Eigen::Map<const Mat3R>(site_xmat_ + 9 * grasp_site_);
    double ve[6], vg[6];
    mj_object_velocity_(mj_model_, mj_data_, 6 /* mjOBJ_SITE */, ee_site_, ve, 0);
    mj_object_velocity_(mj_model_, mj_data_, 6, grasp_site_, vg, 0);  // [angular; linear]
    const Vector3d dv(ve[3] - vg[3], ve[4] - vg[4], ve[5] - vg[5]), dw(ve[0] - vg[0], ve[1] - vg[1], ve[2] - vg[2]);
    const double slack = 1.0 + 1e-9;
    return dp.norm() <= tol_(0) * slack && rotation_angle(Matrix3d(Rg * Re.transpose())) <= tol_(1) * slack &&
           dv.norm() <= tol_(2) * slack && dw.norm() <= tol_(3) * slack;
  }

  // UnifiedController.reference's hand-over after the approach time: the predicted grasp frame
  // (R, p, v, a: from the reference arrays) blended into the measured one (_measured_grasp: pose,
  // twist, torque-free acceleration with the nominal inertia) with the quintic s of
  // reference.quintic_blend over handover_T_.
  void handover(Matrix3d& R, Vector3d& p, Vec6& v, Vec6& a) const {
    const Matrix3d Rc = Eigen::Quaterniond(mc_q_(3), mc_q_(0), mc_q_(1), mc_q_(2)).normalized().toRotationMatrix();
    const Vector3d w_b = mc_w_;
    const Vector3d dw_b = -inertia_lu_.solve(Vector3d(w_b.cross(inertia_ * w_b)));
    const Vector3d w = Rc * w_b, dw = Rc * dw_b, r = Rc * p_grasp_;
    const Vector3d gv = Rc * mc_v_ + w.cross(r);
    const Vector3d ga = dw.cross(r) + w.cross(w.cross(r));
    const Matrix3d gR = Rc * R_grasp_;
    const Vector3d gp = mc_p_ + r;
    Vec6 g_v, g_a;
    g_v << gv, w;
    g_a << ga, dw;
    const double u = (t_meas_ - t_handover_) / handover_T_;
    double s = 1.0, ds = 0.0, dds = 0.0;
    if (u <= 0.0) {
      s = 0.0;
    } else if (u < 1.0) {
      s = u * u * u * (10 - 15 * u + 6 * u * u);
      ds = 30 * u * u * ((1 - u) * (1 - u));
      dds = 60 * u * (1 - u) * (1 - 2 * u);
    }
    ds /= handover_T_;
    dds /= handover_T_ * handover_T_;
    const Vector3d dp = gp - p;
    const Vec6 dv = g_v - v;
    const Vec6 a_new = a + s * (g_a - a);
    Vec6 v_new = v + s * dv;
    v_new.head<3>() += ds * dp;
    Vec6 a_out = a_new;
    a_out.head<3>() += 2 * ds * dv.head<3>() + dds * dp;
    const Vector3d phi = R * log3(Matrix3d(R.transpose() * gR));
    v_new.tail<3>() += ds * phi;
    a_out.tail<3>() += 2 * ds * dv.tail<3>() + dds * phi;
    p = p + s * dp;
    R = exp3(Vector3d(s * phi)) * R;
    v = v_new;
    a = a_out;
  }

  // MujocoPlant._accumulate_impulse: half of this step's impulses, at its start or end
  void impulse(bool end) {
    const double dt = control_period_, h = 0.5 * dt;
    const Mat3R R = Eigen::Map<const Mat3R>(xmat_ + 9 * base_id_);
    const Vector3d f_w = Eigen::Map<const Vector3d>(qfrc_applied_);
    const Vector3d tau_w = R * applied_.segment<3>(3);
    const Vector3d r = Eigen::Map<const Vector3d>(xpos_ + 3 * base_id_) - Eigen::Map<const Vector3d>(subtree_com_);
    imp_tau_ += tau_w * h;
    imp_L_ += (tau_w + r.cross(f_w)) * h;
    if (!end) {
      imp_f_ += f_w * dt;
      imp_joint_ += applied_.segment(6, n_) * dt;
      imp_wheel_ += applied_.segment(6 + n_, r_) * dt;
    }
  }

  // MujocoPlant._monitor's per-step part (joint limits, the grasp pair's exemption, clearance):
  // true if Python must look (an overlap)
  bool monitor() {
    for (int j = 0; j < n_; ++j) {
      const double q = qpos_[arm_qpos_[j]];
      const bool lo = q <= joint_lower_(j), hi = q >= joint_upper_(j);
      if (lo || hi) {
        if (limit_steps_(j) == 0) {
          limit_first_(j) = static_cast<double>(since_take_);
          limit_side_(j) = lo ? -1.0 : 1.0;
        }
        limit_steps_(j) += 1;
      }
    }
    bool exempt = grasp_exempt_[0] != 0.0;
    if (handle_geom_ >= 0) {  // MujocoPlant.update_grasp_exemption
      const double* pe = site_xpos_ + 3 * ee_site_;
      const double* pg = site_xpos_ + 3 * grasp_site_;
      const double dx = pe[0] - pg[0], dy = pe[1] - pg[1], dz = pe[2] - pg[2];
      const bool on = post_ || std::sqrt(dx * dx + dy * dy + dz * dz) < grasp_envelope_;
      if (on != exempt) {
        exempt = on;
        grasp_exempt_[0] = on ? 1.0 : 0.0;
        geom_conaffinity_[handle_geom_] = on ? (handle_affinity_ & ~tool_bit_) : handle_affinity_;
      }
    }
    if (!monitor_clearance_) return false;
    // the pairs in the order of a lower bound of their distance (centre distance minus both
    // bounding-sphere radii): a pair whose bound is above the best distance so far cannot be closer
    const int np = static_cast<int>(order_.size());
    for (int k = 0; k < np; ++k) {
      const int a = pairs_[2 * k], b = pairs_[2 * k + 1];
      const Vector3d d = Eigen::Map<const Vector3d>(geom_xpos_ + 3 * a) - Eigen::Map<const Vector3d>(geom_xpos_ + 3 * b);
      lower_bound_[k] = exempt && grasp_pair_[k] ? std::numeric_limits<double>::infinity()
                                                 : d.norm() - geom_rbound_(a) - geom_rbound_(b);
      order_[k] = k;
    }
    std::sort(order_.begin(), order_.end(), [&](int i, int j) { return lower_bound_[i] < lower_bound_[j]; });
    double best = std::numeric_limits<double>::infinity();
    long arg = -1;
    for (int k : order_) {
      if (lower_bound_[k] >= best) break;
      const double x = mj_geom_distance_(mj_model_, mj_data_, pairs_[2 * k], pairs_[2 * k + 1], distmax_, nullptr);
      if (x < best) {
        best = x;
        arg = k;
      }
    }
    last_clear_ = best;
    if (best < min_clear_) {
      min_clear_ = best;
      min_pair_ = arg;
      min_step_ = since_take_;
    }
    return best < 0.0;
  }

  // MujocoPlant.step
  bool plant_step() {
    impulse(false);
    for (int s = 0; s < substeps_; ++s) {
      if (rk4_) {
        mj_forward_skip_(mj_model_, mj_data_, stage_vel_, 1);
        mj_runge_kutta_(mj_model_, mj_data_, 4);
      } else {
        mj_step_(mj_model_, mj_data_);
      }
      mj_forward_(mj_model_, mj_data_);
    }
    if (!(finite(qpos_, nq_) && finite(qvel_, nv_))) return false;
    impulse(true);
    return true;
  }
};

}  // namespace orbitgrasp

#endif  // ORBITGRASP_WITH_DAQP
