"""Benchmarks of orbitgrasp (issue 6): times measured in one process, reported as ratios.

    python benchmarks/run.py --json results.json [--quick]

Keys of the JSON file:
  dynamics_eval_us            {approach, post_grasp}: the Pinocchio terms one step needs (M, C,
                              J_e, dJ_e/dt; post-grasp also the servicer-only and client terms)
  controller_step_us          {approach, post_grasp}: {median, p99, max} over >= 10,000 steps
                              along a real SIM trajectory (post-grasp: states where both QPs bind)
  controller_step_reference_us the same for the numpy reference path (core="reference")
  dynamics_eval_compiled_us   the same rigid-body terms evaluated inside the compiled core
  controller_to_dynamics_ratio{approach, post_grasp}: median step / median dynamics evaluation
  reference_to_compiled_ratio speed-up of the compiled path over the numpy one
  jitter_reference            {median, p99, p99_to_median}: a fixed numpy workload as long as a
                              post-grasp step, timed the same way (the machine's own tail)
  qp_force_us, qp_torque_us   {median, max}: each QP alone, on the inputs of those steps
  mujoco_step_us              one plant step (mj_step + mj_forward) of the same system
  mission_realtime_factor     simulated s per wall s for the SIM mission (130 s; --quick: 30 s),
                              as `orbitgrasp run` flies it (the compiled mission loop)
  mission_realtime_factor_python_loop  the same mission through the Python loop (loop="python")
  compiled_loop_step_us       {approach, post_grasp, post_grasp_first_300 (the QPs binding)}:
                              {controller, plant}: {median, p99, max, n}, timed inside the
                              compiled loop during that mission (controller: measure, the
                              controller with both QPs, apply; plant: the MuJoCo step)
  scenario_realtime_factor    {scenario: simulated s per wall s}: every scenario shipped in
                              src/orbitgrasp/data/scenarios (found there, sim, hil, hard/*), its
                              whole mission as `orbitgrasp run` flies it; scenario_runs has the
                              wall times, loops and step counts (--quick: at most 30 s each);
                              a scenario on the Basilisk engine is keyed <name>_basilisk
                              (sim_leo_basilisk; left out without the [basilisk] extra);
                              scenario_runs also has cpu_realtime_factor (simulated s per CPU
                              s of the process) and the 1-minute load average before and after
                              each run; --scenario NAME (repeatable) runs only those
  campaign_speedup_2_workers  campaign throughput with 2 workers over 1, on a campaign of 30 s SIM
                              missions sized (and re-run larger if needed) so that it takes >= 20 s
                              of wall time on one worker; `campaign` has the case count, both wall
                              times and the load average
  campaign_1000_cases_wall_s  {local_pool_2_workers, dask_local_cluster_2_workers}: wall time of
                              1000 cases of a 5 s SIM mission, and the load average before and
                              after each (only with --campaign-1000: about 5 minutes each on
                              this machine). --campaigns-only: only these two keys
  scaling                     controller step (median us) for n in (6, 7, 10), r in (3, 4), and
                              the fitted exponent p of step ~ (6 + n + r)^p
  machine                     cpu count, platform, python, numpy, pinocchio, mujoco versions
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _stats(samples_s) -> dict:
    us = np.asarray(samples_s) * 1e6
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "max": float(us.max()), "n": int(len(us))}


def _time(fn, repeat: int) -> list[float]:
    out = []
    pc = time.perf_counter
    for _ in range(repeat):
        t0 = pc()
        fn()
        out.append(pc() - t0)
    return out


def numpy_workload(solves: int):
    """A fixed computation: ``solves`` solves of one 23 x 23 SPD system (a controller's size)."""
    rng = np.random.default_rng(0)
    A = rng.normal(size=(23, 23))
    A = A @ A.T + 23 * np.eye(23)
    b = np.ones(23)

    def work():
        for _ in range(solves):
            np.linalg.solve(A, b)

    return work


def bench_jitter(target_us: float, repeat: int) -> dict:
    """The machine's own timing tail: the fixed numpy workload, with as many solves as make its
    median about ``target_us``, timed like a controller step. Its p99 / median is what this
    machine does to any computation of that length."""
    one = float(np.median(_time(numpy_workload(1), 2000))) * 1e6
    k = max(1, round(target_us / one))
    st = _stats(_time(numpy_workload(k), repeat))
    st["p99_to_median"] = st["p99"] / st["median"]
    st["solves"] = k
    return st


def record_states(scenario, t_approach: float, n_post: int):
    """Fly the mission; keep approach measurements for t < t_approach and the first n_post
    post-grasp measurements (the capture transient, where both QPs bind)."""
    from orbitgrasp.control.unified import UnifiedController
    from orbitgrasp.mission import build_plant, capture_tolerance

    plant = build_plant(scenario)
    ctrl = UnifiedController.from_scenario(scenario)
    tol = capture_tolerance(scenario)
    appr, post = [], []
    qp_inputs = {"force": [], "torque": []}
    # wrap the QPs to record their inputs
    fsolve, tsolve = ctrl.force_qp.solve_problem, ctrl.torque_qp.solve_problem

    def keep(a):  # copies: the compiled core hands the QPs views of buffers it reuses every step
        return tuple(np.array(x) if isinstance(x, np.ndarray) else x for x in a)

    def frec(*a, **k):
        qp_inputs["force"].append((keep(a), k))
        return fsolve(*a, **k)

    def trec(*a, **k):
        if ctrl.phase != "approach":
            qp_inputs["torque"].append((keep(a), k))
        return tsolve(*a, **k)

    ctrl.force_qp.solve_problem, ctrl.torque_qp.solve_problem = frec, trec
    while len(post) < n_post:
        m = plant.measure()
        if not plant.grasped and m.t >= scenario.approach_time - 1e-12 and plant.capture_check().within(tol):
            plant.close_grasp()
            m = plant.measure()
        if m.grasped:
            post.append(m)
        elif m.t < t_approach:
            appr.append(m)
        cmd = ctrl.step(m)
        plant.apply(cmd)
        plant.step()
        if m.t > scenario.approach_time + 30:
            raise RuntimeError("no capture while recording")
    return appr, post, qp_inputs, ctrl


def bench_controller(scenario, appr, post, steps: int, core: str = "compiled"):
    """Controller step timings (approach, post-grasp) and the dynamics they need (Pinocchio's
    Python API, and the same algorithms called from the compiled core)."""
    from orbitgrasp.control.unified import UnifiedController
    from orbitgrasp.model.dynamics import ServicerDynamics

    res = {}
    ctrl = UnifiedController.from_scenario(scenario, core=core)
    for m in appr[:50]:
        ctrl.step(m)
    seq = [appr[k % len(appr)] for k in range(steps)]
    t = []
    pc = time.perf_counter
    for m in seq:
        t0 = pc()
        ctrl.step(m)
        t.append(pc() - t0)
    res["approach"] = _stats(t)
    dyn = ServicerDynamics(ctrl.model)
    qs = [ctrl.state(m) for m in seq[:2000]]
    t = []
    for q, v in qs:
        t0 = pc()
        dyn.evaluate(q, v)
        t.append(pc() - t0)
    dyn_appr = _stats(t)
    # post-grasp: switch the same controller (capture at post[0]) and replay the transient
    ctrl.step(post[0])
    seq = [post[k % len(post)] for k in range(steps)]
    t = []
    for m in seq:
        t0 = pc()
        ctrl.step(m)
        t.append(pc() - t0)
    res["post_grasp"] = _stats(t)
    dsc, cd = ctrl._dyn_sc, ctrl._client_dyn
    t = []
    for m in seq[:2000]:
        q, v = ctrl.state(m)
        t0 = pc()
        ts = dyn.evaluate(q, v)
        dsc.evaluate(q, v)
        qc, vc = ctrl.client_state_from_servicer(q, v, ts)
        cd.evaluate(qc, vc)
        t.append(pc() - t0)
    dyn_post = _stats(t)
    dyn = {"approach": dyn_appr, "post_grasp": dyn_post}
    if ctrl._core is not None:  # the floor inside the compiled core (C++ Pinocchio, one call)
        core = ctrl._core
        for key, post_flag, states in (("approach_compiled", False, qs), ("post_grasp_compiled", True, None)):
            states = states or [ctrl.state(m) for m in seq[:2000]]
            t = []
            for q, v in states:
                t0 = pc()
                core.dynamics(q, v, post_flag)
                t.append(pc() - t0)
            dyn[key] = _stats(t)
    return res, dyn


def bench_qps(qp_inputs, ctrl):
    out = {}
    for key, qp in (("force", ctrl.force_qp), ("torque", ctrl.torque_qp)):
        inputs = qp_inputs[key]
        if not inputs:
            out[key] = None
            continue
        solver = type(qp).solve_problem
        t = []
        pc = time.perf_counter
        for k in range(max(2000, len(inputs))):
            a, kw = inputs[k % len(inputs)]
            t0 = pc()
            solver(qp, *a, **kw)
            t.append(pc() - t0)
        s = _stats(t)
        out[key] = {"median": s["median"], "max": s["max"], "p99": s["p99"]}
    return out


def bench_mujoco(scenario, steps=5000):
    from orbitgrasp.mission import build_plant

    plant = build_plant(scenario)
    for _ in range(100):
        plant.step()
    return _stats(_time(plant.step, steps))


def bench_mission(scenario, duration, loop="auto"):
    """The whole mission's wall time; with the compiled loop also its per-step timing (recorded
    inside the loop: the controller part (measure, eqs. 4-25 with both QPs, apply) and the plant
    step, per phase)."""
    from orbitgrasp import fastloop
    from orbitgrasp.mission import run_mission

    loops, init = [], fastloop.CompiledLoop.__init__

    def recording_init(self, *args, **kwargs):  # every compiled loop of this mission records its steps
        init(self, *args, **kwargs)
        self._loop.record_timing(400_000)
        loops.append(self)

    fastloop.CompiledLoop.__init__ = recording_init
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        r = run_mission(scenario, duration=duration, loop=loop)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        fastloop.CompiledLoop.__init__ = init
    # (cpu_realtime_factor: simulated s per CPU s of this process, what a busy shared machine
    # does not change much)
    out = {"sim_s": r.metrics["sim_time_s"], "wall_s": wall, "realtime_factor": r.metrics["sim_time_s"] / wall,
           "cpu_s": cpu, "cpu_realtime_factor": r.metrics["sim_time_s"] / cpu,
           "captured": r.captured, "loop": r.metrics["mission_loop"],
           "compiled_loop_steps": r.metrics["compiled_loop_steps"], "python_loop_steps": r.metrics["python_loop_steps"]}
    if loops:
        t = loops[0]._loop.timing()
        post = t[:, 0] > 0
        phases = {"approach": t[~post], "post_grasp": t[post], "post_grasp_first_300": t[post][:300]}
        out["step_us"] = {k: {"controller": _stats(v[:, 1]), "plant": _stats(v[:, 2])} for k, v in phases.items() if len(v)}
    return out


def _campaign_text(cases: int, duration_s: float) -> str:
    scales = ", ".join(f"{x:.6f}" for x in np.linspace(0.8, 1.2, cases))
    return f'name = "bench"\nscenario = "sim"\nduration_s = {duration_s}\n[vary]\ngain_scale = [{scales}]\n'


def _import_mission() -> bool:
    import orbitgrasp.mission  # noqa: F401

    return True


def _warm(ex, workers: int) -> None:
    """Start the executor's workers and import the mission code in them before timing."""
    for f in [ex.submit(_import_mission) for _ in range(2 * workers)]:
        f.result()


def _timed_campaign(tmp: Path, tag: str, text: str, executor) -> float:
    from orbitgrasp.studies.campaign import load_campaign, run_campaign

    p = tmp / f"{tag}.toml"
    p.write_text(text)
    t0 = time.perf_counter()
    table = run_campaign(load_campaign(p), tmp / tag, executor=executor)
    wall = time.perf_counter() - t0
    bad = [r for r in table if r.get("status") != "ok"]
    if bad:
        raise RuntimeError(f"campaign {tag}: {len(bad)} cases failed, e.g. {bad[0].get('error')}")
    return wall


CAMPAIGN_MIN_WALL_S = 20.0  # the 1-worker campaign behind campaign_speedup_2_workers takes at least this


def bench_campaign(tmp: Path, duration_s: float = 30.0, min_wall_s: float = CAMPAIGN_MIN_WALL_S) -> dict:
    """Throughput of 2 workers over 1 on the same campaign of ``duration_s`` SIM missions, with
    as many cases as it takes for the 1-worker campaign to last ``min_wall_s`` (workers started
    and the mission code imported before timing).

    The case count is sized from a timed case, and grown and run again while the 1-worker wall
    time stays below ``min_wall_s``: a faster loop or machine cannot turn this into a short
    campaign whose start-up and tail dominate. The 2-worker campaign runs the same cases.
    """
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1) as ex:
        _warm(ex, 1)
        per_case = _timed_campaign(tmp, "probe", _campaign_text(1, duration_s), ex)
        cases = max(8, 2 * math.ceil(1.2 * min_wall_s / per_case / 2))  # even: both workers busy to the end
        for attempt in range(5):
            wall1 = _timed_campaign(tmp, f"c1-{attempt}", _campaign_text(cases, duration_s), ex)
            if wall1 >= min_wall_s:
                break
            cases = 2 * math.ceil(1.2 * cases * min_wall_s / wall1 / 2)
        else:
            raise RuntimeError(f"the 1-worker campaign stayed below {min_wall_s:.0f} s ({wall1:.1f} s, {cases} cases)")
    with ProcessPoolExecutor(2) as ex:
        _warm(ex, 2)
        wall2 = _timed_campaign(tmp, "c2", _campaign_text(cases, duration_s), ex)
    return {"cases": cases, "mission_s": duration_s, "wall_1_worker_s": wall1, "wall_2_workers_s": wall2,
            "speedup": wall1 / wall2, "min_wall_1_worker_s": min_wall_s, "load_average_1_5_15": os.getloadavg()}


def bench_campaign_1000(tmp: Path, cases: int = 1000, duration_s: float = 5.0) -> dict:
    """``cases`` cases of a ``duration_s`` SIM mission on the local process pool and on a Dask
    cluster on this machine (``--dask local``), 2 workers each, started before timing; the load
    average (1, 5, 15 min) after each, since the machine may be shared."""
    from orbitgrasp.studies.campaign import make_executor

    out = {"cases": cases, "mission_s": duration_s, "load_average_before": os.getloadavg()}
    for tag, dask in (("local_pool_2_workers", None), ("dask_local_cluster_2_workers", "local")):
        ex, close = make_executor(dask, 2)
        try:
            _warm(ex, 2)
            out[tag] = _timed_campaign(tmp, tag, _campaign_text(cases, duration_s), ex)
            out[f"{tag}_load_average_after"] = os.getloadavg()
            print(f"  {tag}: {out[tag]:.1f} s", file=sys.stderr)
        finally:
            close()
    return out


def shipped_scenarios() -> list[str]:
    """Every scenario file shipped with the package, as load_scenario names (sim, hard/noise...)."""
    from importlib import resources

    root = Path(str(resources.files("orbitgrasp") / "data" / "scenarios"))
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.toml"))


def bench_scenarios(quick: bool, only=None) -> dict:
    """Each shipped scenario's whole mission (as `orbitgrasp run`), realtime factor (``only``:
    just these names)."""
    from orbitgrasp.scenario import bundled_scenario, load_scenario

    import importlib.util

    runs = {}
    names = shipped_scenarios()
    if only:
        unknown = sorted(set(only) - set(names))
        if unknown:
            raise SystemExit(f"benchmarks/run.py: no shipped scenario {', '.join(unknown)} (shipped: {', '.join(names)})")
        names = [n for n in names if n in only]
    for name in names:
        sc = load_scenario(str(bundled_scenario(name)))
        duration = min(30.0, sc.spec.simulation.duration_s) if quick else None
        key = name
        if sc.spec.simulation.engine == "basilisk":  # (sim_leo: the key sim_leo_basilisk)
            key = f"{name}_basilisk"
            if importlib.util.find_spec("Basilisk") is None:
                print(f"  {key}: skipped (Basilisk is not installed: pip install -e \".[basilisk]\")", file=sys.stderr)
                continue
        print(f"  {key} ...", file=sys.stderr)
        load0 = os.getloadavg()[0]
        runs[key] = {k: v for k, v in bench_mission(sc, duration).items() if k != "step_us"}
        runs[key]["load_average_before_after"] = [load0, os.getloadavg()[0]]
    return runs


def scaled_scenario(base, n: int, r: int):
    """The SIM scenario with an n-joint arm (LWR-like links repeated) and r wheels."""
    from orbitgrasp.model.description import ArmDescription, orthogonal_wheels, pyramid_wheels

    arm = base.servicer.arm
    first, last = list(arm.joints[:-1]), arm.joints[-1]  # the last joint carries the tool: keep it last
    middle = [dataclasses.replace(first[k % len(first)], name=f"extra{k + 1}") for k in range(max(0, n - 1 - len(first)))]
    joints = (first + middle)[: n - 1] + [last]
    new_arm = ArmDescription(tuple(joints), arm.mount_body, arm.ee_rotation, arm.ee_translation, "scaled")
    w = base.servicer.wheels[0]
    wheels = (pyramid_wheels(4, np.radians(30), 0.35, -0.3, w.mass, w.axial_inertia, w.transverse_inertia)
              if r == 4 else orthogonal_wheels(0.35, w.mass, w.axial_inertia, w.transverse_inertia))
    serv = dataclasses.replace(base.servicer, arm=new_arm, wheels=wheels)
    q0 = np.resize(base.q0_arm, n)
    K = np.resize(base.gains_approach.K_Pn, n)
    ga = dataclasses.replace(base.gains_approach, K_Pn=K, dd_scale=np.ones(n))
    gp = dataclasses.replace(base.gains_post, K_Pn=K, dd_scale=np.resize(base.gains_post.dd_scale, n))
    return dataclasses.replace(base, servicer=serv, q0_arm=q0, q_grasp=q0, gains_approach=ga, gains_post=gp)


def bench_scaling(base, steps=2000):
    from orbitgrasp.control.unified import UnifiedController
    from orbitgrasp.ports import Measurement

    rows = []
    for n in (6, 7, 10):
        for r in (3, 4):
            sc = scaled_scenario(base, n, r)
            ctrl = UnifiedController.from_scenario(sc)
            rng = np.random.default_rng(0)
            m = Measurement(t=0.0, base_position=np.zeros(3), base_quaternion=np.array([0, 0, 0, 1.0]),
                            base_twist=rng.normal(size=6) * 0.01, joint_positions=q0 if (q0 := sc.q0_arm) is not None else None,
                            joint_velocities=rng.normal(size=n) * 0.01, wheel_velocities=rng.normal(size=r),
                            client_position=sc.client_position0, client_quaternion=np.array([0, 0, 0, 1.0]),
                            client_twist=sc.client_twist0)
            for _ in range(20):
                ctrl.step(m)
            t = []
            pc = time.perf_counter
            for k in range(steps):
                m.t = k * 1e-3
                t0 = pc()
                ctrl.step(m)
                t.append(pc() - t0)
            rows.append({"n": n, "r": r, "N": 6 + n + r, "median_us": float(np.median(t) * 1e6)})
    N = np.array([x["N"] for x in rows], dtype=float)
    T = np.array([x["median_us"] for x in rows])
    p = float(np.polyfit(np.log(N), np.log(T), 1)[0])
    return {"rows": rows, "exponent": p}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True, help="write the results here")
    ap.add_argument("--quick", action="store_true", help="30 s mission instead of 130 s")
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--scenarios-only", action="store_true",
                    help="only scenario_realtime_factor (every shipped scenario), then the table")
    ap.add_argument("--scenario", action="append", default=None, metavar="NAME",
                    help="with --scenarios-only: only this shipped scenario (repeatable; e.g. sim, hard/noise)")
    ap.add_argument("--campaigns-only", action="store_true",
                    help="only the campaign figures (campaign_speedup_2_workers; with --campaign-1000 that too)")
    ap.add_argument("--campaign-1000", action="store_true",
                    help="also campaign_1000_cases_wall_s (about 10 minutes on 2 cores)")
    ap.add_argument("--campaign-cases", type=int, default=1000,
                    help="cases of that campaign (fewer for a shorter run; the JSON says how many)")
    args = ap.parse_args(argv)

    import mujoco
    import pinocchio

    from orbitgrasp.scenario import load_scenario

    sc = load_scenario("sim")
    out = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": sys.version.split()[0],
                       "numpy": np.__version__, "pinocchio": pinocchio.__version__, "mujoco": mujoco.__version__}}
    if args.campaigns_only:
        campaigns(out, args)
        Path(args.json).write_text(json.dumps(out, indent=2))
        print_campaigns(out)
        return 0
    print("every shipped scenario ...", file=sys.stderr)
    runs = bench_scenarios(args.quick, args.scenario)
    out["scenario_realtime_factor"] = {k: v["realtime_factor"] for k, v in runs.items()}
    out["scenario_runs"] = runs
    if args.scenarios_only:
        Path(args.json).write_text(json.dumps(out, indent=2))
        print_scenarios(out)
        return 0
    print("recording a SIM trajectory ...", file=sys.stderr)
    appr, post, qp_inputs, rec_ctrl = record_states(sc, t_approach=10.0, n_post=300)
    print("controller step ...", file=sys.stderr)
    steps, dyn = bench_controller(sc, appr, post, args.steps)
    print("controller step, numpy reference path ...", file=sys.stderr)
    steps_ref, _ = bench_controller(sc, appr, post, max(2000, args.steps // 5), core="reference")
    out["dynamics_eval_us"] = {k: dyn[k] for k in ("approach", "post_grasp")}
    out["dynamics_eval_compiled_us"] = {k: dyn[f"{k}_compiled"] for k in ("approach", "post_grasp") if f"{k}_compiled" in dyn}
    out["controller_step_us"] = steps
    out["controller_step_reference_us"] = steps_ref
    out["controller_to_dynamics_ratio"] = {k: steps[k]["median"] / dyn[k]["median"] for k in steps}
    out["controller_p99_to_median"] = {k: steps[k]["p99"] / steps[k]["median"] for k in steps}
    out["reference_to_compiled_ratio"] = {k: steps_ref[k]["median"] / steps[k]["median"] for k in steps}
    out["jitter_reference"] = bench_jitter(steps["post_grasp"]["median"], args.steps)
    qps = bench_qps(qp_inputs, rec_ctrl)
    out["qp_force_us"] = qps["force"]
    out["qp_torque_us"] = qps["torque"]
    out["mujoco_step_us"] = bench_mujoco(sc)
    print("scaling ...", file=sys.stderr)
    out["scaling"] = bench_scaling(sc)
    campaigns(out, args)
    print("mission ...", file=sys.stderr)
    mission = bench_mission(sc, 30.0 if args.quick else None)
    out["mission_realtime_factor"] = mission["realtime_factor"]
    out["mission"] = mission
    if "step_us" in mission:
        out["compiled_loop_step_us"] = mission["step_us"]
    mission_py = bench_mission(sc, 30.0 if args.quick else None, loop="python")
    out["mission_realtime_factor_python_loop"] = mission_py["realtime_factor"]
    out["mission_python_loop"] = mission_py
    Path(args.json).write_text(json.dumps(out, indent=2))
    print_table(out)
    print_scenarios(out)
    return 0


def campaigns(out: dict, args) -> None:
    """campaign_speedup_2_workers (and campaign_1000_cases_wall_s with --campaign-1000) into ``out``."""
    print("campaign (1 worker, then 2) ...", file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        camp = bench_campaign(Path(tmp))
    out["campaign_speedup_2_workers"] = camp["speedup"]
    out["campaign"] = camp
    if args.campaign_1000:
        print(f"{args.campaign_cases}-case campaigns (local pool, Dask local cluster) ...", file=sys.stderr)
        with tempfile.TemporaryDirectory() as tmp:
            out["campaign_1000_cases_wall_s"] = bench_campaign_1000(Path(tmp), cases=args.campaign_cases)


def _campaign_rows(o: dict) -> list[tuple[str, str]]:
    c = o["campaign"]
    rows = [("campaign_speedup_2_workers", f"{o['campaign_speedup_2_workers']:.2f} ({c['cases']} cases of "
                                           f"{c['mission_s']:.0f} s: {c['wall_1_worker_s']:.1f} s on 1 worker, "
                                           f"{c['wall_2_workers_s']:.1f} s on 2)")]
    c1000 = o.get("campaign_1000_cases_wall_s")
    if c1000:
        rows.append((f"campaign_1000_cases_wall_s, {c1000['cases']} cases (local pool / Dask, 2 workers)",
                     f"{c1000['local_pool_2_workers']:.1f} / {c1000['dask_local_cluster_2_workers']:.1f}"))
    return rows


def print_campaigns(o: dict) -> None:
    rows = _campaign_rows(o)
    w = max(len(r[0]) for r in rows)
    for k, v in rows:
        print(f"{k.ljust(w)}  {v}")


def print_scenarios(o: dict) -> None:
    runs = o["scenario_runs"]
    w = max(len(k) for k in runs)
    print(f"{'scenario_realtime_factor'.ljust(w)}  factor  per CPU s  sim s  wall s  load  loop (compiled / python steps)")
    for k, r in runs.items():
        load = r.get("load_average_before_after", [math.nan])[0]
        print(f"{k.ljust(w)}  {r['realtime_factor']:6.2f}  {r['cpu_realtime_factor']:9.2f}  {r['sim_s']:5.0f}  "
              f"{r['wall_s']:6.1f}  {load:4.1f}  {r['loop']} "
              f"({r['compiled_loop_steps']} / {r['python_loop_steps']})")


def print_table(o: dict) -> None:
    d, c = o["dynamics_eval_us"], o["controller_step_us"]
    cr, dc = o["controller_step_reference_us"], o.get("dynamics_eval_compiled_us") or {}
    rows = [
        ("dynamics_eval_us (approach / post-grasp)", f"{d['approach']['median']:.1f} / {d['post_grasp']['median']:.1f}"),
        ("  same terms inside the compiled core", " / ".join(f"{dc[k]['median']:.1f}" for k in dc) or "-"),
        ("controller_step_reference_us numpy (median)", f"{cr['approach']['median']:.1f} / {cr['post_grasp']['median']:.1f}"),
        ("controller_step_us approach (median / p99)", f"{c['approach']['median']:.1f} / {c['approach']['p99']:.1f}"),
        ("controller_step_us post-grasp (median / p99)", f"{c['post_grasp']['median']:.1f} / {c['post_grasp']['p99']:.1f}"),
        ("step / dynamics (approach / post-grasp)", " / ".join(f"{v:.2f}" for v in o["controller_to_dynamics_ratio"].values())),
        ("p99 / median (approach / post-grasp)", " / ".join(f"{v:.2f}" for v in o["controller_p99_to_median"].values())),
        ("  a fixed numpy workload of that length", f"{o['jitter_reference']['p99_to_median']:.2f} (median {o['jitter_reference']['median']:.1f} us)"),
        ("qp_force_us (median / max)", f"{o['qp_force_us']['median']:.1f} / {o['qp_force_us']['max']:.1f}" if o["qp_force_us"] else "-"),
        ("qp_torque_us (median / max)", f"{o['qp_torque_us']['median']:.1f} / {o['qp_torque_us']['max']:.1f}" if o["qp_torque_us"] else "-"),
        ("mujoco_step_us (median)", f"{o['mujoco_step_us']['median']:.1f}"),
        ("mission_realtime_factor (compiled loop)", f"{o['mission_realtime_factor']:.2f}"),
        ("  the same mission, Python loop", f"{o['mission_realtime_factor_python_loop']:.2f}"),
    ]
    cl = o.get("compiled_loop_step_us") or {}
    for k, v in cl.items():
        ctl, pl = v["controller"], v["plant"]
        rows.append((f"compiled loop, {k}: controller (median / p99), plant", f"{ctl['median']:.1f} / {ctl['p99']:.1f} "
                     f"(p99 / median {ctl['p99'] / ctl['median']:.2f}), {pl['median']:.1f}"))
    rows += _campaign_rows(o)
    rows.append(("scaling exponent p (step ~ N^p)", f"{o['scaling']['exponent']:.2f}"))
    w = max(len(r[0]) for r in rows)
    for k, v in rows:
        print(f"{k.ljust(w)}  {v}")
    print("scaling: " + ", ".join(f"n={x['n']} r={x['r']}: {x['median_us']:.0f} us" for x in o["scaling"]["rows"]))


if __name__ == "__main__":
    sys.exit(main())
