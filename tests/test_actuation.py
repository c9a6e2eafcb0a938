"""On/off thrusters (orbitgrasp.actuation): layout, allocation, attainable box, modulation.

Every claim of the modules' docstrings is checked as a property, against an independent solver
(SciPy's LP) where there is one.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

from orbitgrasp.actuation import (
    LayoutSpec,
    PulseModulator,
    SchmittTrigger,
    ThrusterAllocator,
    ThrusterLayout,
    build_layout,
    check_layout,
    layout_torque_box,
    load_layout,
    max_scale,
    parse_layout,
)
from orbitgrasp.actuation.thrusters import AUTHORITY_TOLERANCE
from orbitgrasp.errors import ScenarioError, ThrusterCommandError, ThrusterLayoutError

SIM_HALF_EXTENTS = [0.575, 1.2, 0.565]


def _pods12():
    spec = LayoutSpec(layout="pods12", max_force_N=10.0, min_on_time_s=0.02, valve_period_s=0.1, isp_s=220.0)
    return build_layout(spec, SIM_HALF_EXTENTS)


@pytest.fixture(scope="module")
def sim():
    return load_layout("sim")


@pytest.fixture(scope="module")
def layouts(sim):
    return {"sim": sim, "hil": load_layout("hil"), "pods12": _pods12()}


def _subset(layout: ThrusterLayout, keep) -> ThrusterLayout:
    keep = np.asarray(keep)
    return ThrusterLayout(tuple(np.array(layout.names)[keep]), layout.positions[keep], layout.directions[keep],
                          layout.max_force[keep], layout.min_on_time[keep], layout.valve_period, layout.isp[keep])


def _in_cone(B, e) -> bool:
    """Independent test: is e a non-negative combination of B's columns (no upper bound)?"""
    for method in ("highs", "highs-ipm"):
        res = linprog(np.zeros(B.shape[1]), A_eq=B, b_eq=e, bounds=[(0, None)] * B.shape[1], method=method)
        if res.status in (0, 2):
            return res.status == 0
    raise AssertionError(f"reference LP failed: {res.message}")


def _min_propellant(layout, w):
    res = linprog(layout.propellant_per_impulse, A_eq=layout.B, b_eq=w,
                  bounds=[(0, f) for f in layout.max_force], method="highs")
    assert res.status == 0
    return res.fun


# --------------------------------------------------------------------------------------------
# layout


def test_wrench_map_is_direction_and_moment_about_the_base_origin(sim):
    i = sim.names.index("P1+z")
    r = np.array([0.575 + 0.1, 1.2 + 0.1, 0.0])  # pod 1 on the (+x, +y) edge, 0.1 m standoff
    np.testing.assert_allclose(sim.positions[i], r)
    np.testing.assert_allclose(sim.B[:, i], [0, 0, 1, r[1], -r[0], 0], atol=1e-15)
    u = np.zeros(sim.count)
    u[i] = 22.0
    np.testing.assert_allclose(sim.wrench(u), 22.0 * sim.B[:, i])
    np.testing.assert_allclose(np.linalg.norm(sim.directions, axis=1), 1.0)


@pytest.mark.parametrize("name", ["sim", "hil"])
def test_bundled_layouts_fly_every_axis_and_the_papers_torque_box(layouts, name):
    lay = layouts[name]
    assert lay.count == 16
    auth = check_layout(lay)
    assert np.all(auth > 40.0)  # N and N m: at least two thrusters' worth along every axis
    box = layout_torque_box(lay)
    assert np.all(box >= 15.0)  # tau_b,max of the paper is inside what the layout can always give


def test_pods16_survives_the_loss_of_any_one_thruster(sim):
    for i in range(sim.count):
        auth = check_layout(_subset(sim, [j for j in range(sim.count) if j != i]))
        assert auth.min() >= 22.0 - 1e-6


def test_pods12_is_usable_and_minimal():
    lay = _pods12()
    assert lay.count == 12
    check_layout(lay)
    in_plane = [i for i, n in enumerate(lay.names) if not n.endswith("z")]
    assert len(in_plane) == 4
    for i in in_plane:  # each in-plane thruster is needed: without it some direction is lost
        sub = _subset(lay, [j for j in range(lay.count) if j != i])
        with pytest.raises(ThrusterLayoutError) as exc:
            check_layout(sub)
        e = exc.value.direction
        assert not _in_cone(sub.B, e)  # the named direction really is out of reach
        assert _in_cone(lay.B, e)
        axis = exc.value.axis
        assert f"{'force along' if axis[1] == 'f' else 'torque about'} {axis[0]}{axis[-1]}" in str(exc.value)


def test_unusable_layout_is_refused_naming_the_direction(sim):
    keep = [i for i, n in enumerate(sim.names) if n != "P1-x" and n != "P3-x"]  # no thruster pushes -x
    with pytest.raises(ThrusterLayoutError) as exc:
        check_layout(_subset(sim, keep), "layout.toml")
    err = exc.value
    assert err.axis == "-fx"
    np.testing.assert_array_equal(err.direction, [-1, 0, 0, 0, 0, 0])
    assert "force along -x" in str(err) and str(err).startswith("layout.toml: servicer.thrusters")
    assert "\n" not in str(err)
    # only +-z thrusters: no force in the plane, no torque about z
    zonly = [i for i, n in enumerate(sim.names) if n.endswith("z")]
    with pytest.raises(ThrusterLayoutError) as exc:
        check_layout(_subset(sim, zonly))
    assert exc.value.axis == "+fx" and "tau_z" in str(exc.value)


def test_layout_data_errors_name_the_field():
    good = {"name": "a", "position_m": [1, 0, 0], "direction": [0, 1, 0], "max_force_N": 10,
            "min_on_time_s": 0.02, "valve_period_s": 0.1, "isp_s": 220}
    with pytest.raises(ScenarioError, match=r"servicer\.thrusters\.thruster\.0\.direction"):
        parse_layout({"layout": "custom", "thruster": [{**good, "direction": [0, 0, 0]}]}, source="x.toml")
    with pytest.raises(ScenarioError, match=r"servicer\.thrusters\.thruster\.0\.isp_s.*required"):
        parse_layout({"layout": "custom", "thruster": [{k: v for k, v in good.items() if k != "isp_s"}]})
    with pytest.raises(ScenarioError, match=r"servicer\.thrusters\.max_force_N"):
        parse_layout({"layout": "pods16", "max_force_N": -1, "min_on_time_s": 0.02, "valve_period_s": 0.1, "isp_s": 220}, SIM_HALF_EXTENTS)
    with pytest.raises(ScenarioError, match="unknown key"):
        parse_layout({"layout": "pods16", "max_force": 22}, SIM_HALF_EXTENTS)
    with pytest.raises(ThrusterLayoutError, match="one valve_period_s"):
        parse_layout({"layout": "custom", "thruster": [good, {**good, "name": "b", "valve_period_s": 0.2}]})
    with pytest.raises(ThrusterLayoutError, match="half-extents"):
        parse_layout({"layout": "pods16", "max_force_N": 22, "min_on_time_s": 0.02, "valve_period_s": 0.1, "isp_s": 220})
    # a custom layout equal to the named one is accepted and gives the same wrench map
    sim = load_layout("sim")
    entries = [{"name": n, "position_m": list(p), "direction": list(d), "max_force_N": 22.0, "min_on_time_s": 0.02,
                "valve_period_s": 0.1, "isp_s": 220.0} for n, p, d in zip(sim.names, sim.positions, sim.directions)]
    custom = parse_layout({"layout": "custom", "thruster": entries})
    np.testing.assert_allclose(custom.B, sim.B)
    with pytest.raises(ScenarioError, match="no bundled layout"):
        load_layout("nope")


def test_layout_files_load_and_bad_files_name_themselves(tmp_path):
    good = tmp_path / "pods.toml"
    good.write_text('[servicer.thrusters]\nlayout = "pods12"\nmax_force_N = 10.0\nmin_on_time_s = 0.02\n'
                    'valve_period_s = 0.1\nisp_s = 290.0\nhalf_extents_m = [0.5, 0.5, 0.5]\n')
    lay = load_layout(good)
    assert lay.count == 12 and np.all(lay.isp == 290.0)
    np.testing.assert_allclose(np.abs(lay.positions[:, :2]), 0.6)
    bad = tmp_path / "bad.toml"
    bad.write_text("[servicer.thrusters\nlayout = 1\n")
    with pytest.raises(ScenarioError, match=r"bad\.toml: not valid TOML"):
        load_layout(bad)
    empty = tmp_path / "empty.toml"
    empty.write_text('name = "x"\n')
    with pytest.raises(ScenarioError, match=r"empty\.toml: servicer\.thrusters: a \[servicer\.thrusters\] table"):
        load_layout(empty)
    unusable = tmp_path / "unusable.toml"
    unusable.write_text('[servicer.thrusters]\nlayout = "custom"\n[[servicer.thrusters.thruster]]\n'
                        'position_m = [1, 0, 0]\ndirection = [0, 1, 0]\nmax_force_N = 10\nmin_on_time_s = 0.02\n'
                        'valve_period_s = 0.1\nisp_s = 220\n')
    with pytest.raises(ThrusterLayoutError, match=r"unusable\.toml: servicer\.thrusters: thrusters that can produce force along \+x"):
        load_layout(unusable)


# --------------------------------------------------------------------------------------------
# allocation


@pytest.mark.parametrize("name", ["sim", "pods12"])
def test_allocation_reproduces_feasible_wrenches_with_minimal_propellant(layouts, name):
    lay = layouts[name]
    alloc = ThrusterAllocator(lay)
    rng = np.random.default_rng(1)
    for k in range(60):
        u0 = rng.uniform(0, 1, lay.count) * lay.max_force * rng.choice([0.1, 0.5, 1.0])
        if k % 3 == 0:  # sparse: a few thrusters near their limit
            u0 = u0 * (rng.uniform(size=lay.count) < 0.3)
        w = lay.B @ u0  # attainable by construction
        a = alloc.allocate(w[:3], w[3:])
        assert a.exact and a.ok and a.torque_scale == 1.0 and a.force_scale == 1.0
        np.testing.assert_allclose(a.wrench, w, atol=1e-6 * lay.max_force.max())
        assert np.all(a.forces >= 0) and np.all(a.forces <= lay.max_force)
        np.testing.assert_allclose(a.wrench, lay.B @ a.forces)
        if k % 6 == 0:  # propellant-minimal among the exact allocations (SciPy's LP)
            best = _min_propellant(lay, w)
            assert a.propellant_rate <= best * (1 + 1e-6) + 1e-12
            assert a.propellant_rate >= best * (1 - 1e-6) - 1e-12
            assert a.propellant_rate <= u0 @ lay.propellant_per_impulse * (1 + 1e-6) + 1e-12


def _lp_torque_first(lay, f, t):
    """Independent reference (SciPy): alpha_tau, then alpha_f, of the allocation docstring."""
    n = lay.count
    bounds = [(0, fm) for fm in lay.max_force] + [(0, 1), (0, 1)]
    A_eq = np.hstack([lay.B, -np.r_[np.zeros(3), t][:, None], -np.r_[f, np.zeros(3)][:, None]])
    c = np.zeros(n + 2)
    c[n] = -1
    r1 = linprog(c, A_eq=A_eq, b_eq=np.zeros(6), bounds=bounds, method="highs")
    a = r1.x[n]
    A2 = np.hstack([lay.B, -np.r_[f, np.zeros(3)][:, None]])
    c2 = np.zeros(n + 1)
    c2[n] = -1
    r2 = linprog(c2, A_eq=A2, b_eq=np.r_[np.zeros(3), a * t], bounds=bounds[:-1], method="highs")
    return a, r2.x[n]


@pytest.mark.parametrize("name", ["sim", "pods12"])
def test_allocation_saturates_torque_first_keeping_directions(layouts, name):
    lay = layouts[name]
    alloc = ThrusterAllocator(lay)
    rng = np.random.default_rng(2)
    seen = {"torque_cut": 0, "force_only_cut": 0}
    for k in range(40):
        f = rng.normal(size=3) * rng.choice([20.0, 80.0, 200.0])
        t = rng.normal(size=3) * rng.choice([5.0, 40.0, 200.0])
        a = alloc.allocate(f, t)
        assert a.ok
        assert np.all(a.forces >= 0) and np.all(a.forces <= lay.max_force)
        np.testing.assert_allclose(a.wrench, lay.B @ a.forces)
        ref_a, ref_b = _lp_torque_first(lay, f, t)
        if a.exact:
            assert ref_a >= 1 - 1e-7 and ref_b >= 1 - 1e-7
            continue
        assert 0 <= a.torque_scale <= 1 and 0 <= a.force_scale <= 1
        # directions kept: the realized torque and force are the commanded ones, scaled
        np.testing.assert_allclose(a.wrench[3:], a.torque_scale * t, atol=1e-5 * max(1, np.abs(t).max()))
        np.testing.assert_allclose(a.wrench[:3], a.force_scale * f, atol=1e-5 * max(1, np.abs(f).max()))
        # the scales are the largest ones (torque first), as SciPy's LP finds them
        assert a.torque_scale == pytest.approx(ref_a, abs=1e-5)
        assert a.force_scale == pytest.approx(ref_b, abs=1e-4)
        seen["torque_cut" if ref_a < 1 - 1e-6 else "force_only_cut"] += 1
    assert seen["torque_cut"] > 0 and seen["force_only_cut"] > 0  # both saturation cases were exercised


def test_allocation_keeps_an_attainable_torque_when_the_force_is_too_large(sim):
    f, t = np.array([500.0, 0, 0]), np.array([10.0, -5.0, 3.0])
    a = ThrusterAllocator(sim).allocate(f, t)
    assert not a.exact
    assert a.torque_scale == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(a.wrench[3:], t, atol=1e-5)
    ref_a, ref_b = _lp_torque_first(sim, f, t)
    assert ref_a == pytest.approx(1.0) and 0 < ref_b < 44.0 / 500.0 + 1e-9  # at most two 22 N thrusters along +x
    assert a.wrench[0] == pytest.approx(ref_b * 500.0, rel=1e-5)  # all that is left along +x
    assert np.all(np.abs(a.wrench[1:3]) < 1e-5)


@pytest.mark.parametrize("f, t", [([1e9, 1e9, 0.0], [1e8, 0.0, 0.0]), ([0.0, 0.0, 0.0], [1e7, -1e7, 3.0]),
                                  ([1e12, 0.0, 0.0], [0.0, 0.0, 0.0]), ([1e6, -3.0, 2.0], [0.0, 0.0, 1e5])])
def test_allocation_saturates_absurd_commands_as_well_as_moderate_ones(sim, f, t):
    f, t = np.array(f), np.array(t)
    a = ThrusterAllocator(sim).allocate(f, t)
    ref_a, ref_b = _lp_torque_first(sim, f, t) if np.any(t) else (1.0, max_scale(sim.B, sim.max_force, np.r_[f, 0, 0, 0]))
    assert a.ok and not a.exact
    assert np.all(a.forces >= 0) and np.all(a.forces <= sim.max_force)
    assert a.torque_scale == pytest.approx(ref_a, rel=1e-5)
    assert a.force_scale == pytest.approx(ref_b, rel=1e-4, abs=1e-12)
    np.testing.assert_allclose(a.wrench, np.r_[a.force_scale * f, a.torque_scale * t], atol=1e-4)


def test_allocation_rejects_bad_commands(sim):
    alloc = ThrusterAllocator(sim)
    with pytest.raises(ThrusterCommandError):
        alloc.allocate([np.nan, 0, 0], [0, 0, 0])
    with pytest.raises(ThrusterCommandError):
        alloc.allocate([0, 0], [0, 0, 0])
    a = alloc.allocate([0, 0, 0], [0, 0, 0])
    assert a.exact and np.all(a.forces < 1e-9)  # nothing commanded, nothing fired


# --------------------------------------------------------------------------------------------
# attainable torque box


@pytest.mark.parametrize("force_box", [None, [10.0, 10.0, 20.0]])
def test_attainable_torque_box_is_attainable_and_maximal(sim, force_box):
    box = layout_torque_box(sim, force_box)
    assert np.all(box > 0)
    fb = np.zeros(3) if force_box is None else np.asarray(force_box)
    alloc = ThrusterAllocator(sim)
    f_vertices = list(itertools.product(*[(-x, x) for x in fb])) if force_box is not None else [(0, 0, 0)]
    for fv in f_vertices:
        for sv in itertools.product((-1.0, 1.0), repeat=3):
            tv = np.array(sv) * box
            a = alloc.allocate(np.array(fv), tv)
            assert a.exact
            np.testing.assert_allclose(a.wrench, np.r_[fv, tv], atol=1e-6 * 22)
    # 1 % larger in the same shape and some vertex is out of reach
    out = 0
    for fv in f_vertices:
        for sv in itertools.product((-1.0, 1.0), repeat=3):
            out += not alloc.allocate(np.array(fv), 1.01 * np.array(sv) * box).exact
    assert out > 0


def test_torque_box_shrinks_when_the_force_box_takes_the_thrusters(sim):
    small = layout_torque_box(sim, [0.0, 0.0, 80.0])  # the +-z thrusters mostly busy with f_z
    free = layout_torque_box(sim)
    assert np.all(small <= free + 1e-9) and np.any(small < 0.5 * free)
    assert np.all(layout_torque_box(sim, [0.0, 0.0, 100.0]) == 0)  # 100 N along z is out of reach (88 N)


# --------------------------------------------------------------------------------------------
# modulation


def _run(mod, commands):
    """Feed a (K, N) command sequence; return the on-times and the worst tracking error at the
    period boundaries (commanded armed impulse minus realized)."""
    taus, worst = [], 0.0
    for c in commands:
        taus.append(mod.step(c))
        err = mod.commanded_impulse - mod.dropped_impulse - mod.realized_impulse
        np.testing.assert_allclose(err, mod.remainder, atol=1e-9)
        worst = max(worst, float(np.max(np.abs(err) / mod.bound)))
    return np.array(taus), worst


def _check_on_times(mod, taus):
    T, tmin = mod.T, mod.t_min
    assert np.all((taus == 0) | ((taus >= tmin - 1e-12) & (taus <= T + 1e-12)))


def _open_runs(taus, T, dt):
    """Contiguous open intervals (s) of each valve on a dt grid, from the on-times."""
    steps = int(round(T / dt))
    grid = np.arange(steps) * dt
    timeline = np.concatenate([(tau[None, :] > grid[:, None] + 1e-12) for tau in taus])  # (K*steps, N)
    runs = []
    for j in range(taus.shape[1]):
        x = np.r_[0, timeline[:, j].astype(int), 0]
        d = np.diff(x)
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        runs.append((ends - starts) * dt)
    return runs


@pytest.mark.parametrize("level", [0.0005, 0.03, 0.15, 0.21, 0.5, 0.97, 1.0])
def test_modulator_tracks_a_constant_command_within_half_an_impulse_bit(level):
    f_max = np.array([22.0, 10.0])
    mod = PulseModulator(f_max, [0.02, 0.03], 0.1, on_level=0.0)
    taus, worst = _run(mod, np.tile(level * f_max, (400, 1)))
    assert worst <= 1.0 + 1e-9
    _check_on_times(mod, taus)
    # over the run, the realized mean force equals the commanded one to within bound / duration
    duration = 400 * 0.1
    np.testing.assert_allclose(mod.realized_impulse / duration, level * f_max, atol=float(mod.bound.max()) / duration + 1e-12)


def test_modulator_tracks_a_ramp_with_resolution_and_keeps_the_minimum_on_time():
    f_max = np.array([22.0, 22.0, 5.0])
    mod = PulseModulator(f_max, [0.02, 0.05, 0.01], 0.1, resolution=0.001, on_level=0.0)
    k = np.arange(600)
    ramp = np.clip(k / 500.0, 0, 1)[:, None] * f_max  # 0 to f_max in 50 s, then held
    ramp[:, 1] = f_max[1] * (1 - np.clip(k / 500.0, 0, 1))  # and one falling
    taus, worst = _run(mod, ramp)
    assert worst <= 1.0 + 1e-9
    _check_on_times(mod, taus)
    m = taus / 0.001
    np.testing.assert_allclose(m, np.round(m), atol=1e-6)  # whole control steps
    runs = _open_runs(taus, 0.1, 0.001)
    for j, r in enumerate(runs):
        assert len(r) == mod.pulses[j] and len(r) > 0
        assert np.all(r >= mod.t_min[j] - 1e-9)


def test_modulator_bound_holds_for_random_commands_and_is_nearly_reached():
    rng = np.random.default_rng(3)
    f_max = np.full(8, 22.0)
    mod = PulseModulator(f_max, 0.02, 0.1, resolution=0.001, on_level=0.0)
    cmds = rng.uniform(0, 1, (2000, 8)) ** 3 * f_max  # mostly small, sometimes full
    taus, worst = _run(mod, cmds)
    assert worst <= 1.0 + 1e-9
    assert worst > 0.8  # the bound is not loose by orders of magnitude
    _check_on_times(mod, taus)
    for j, r in enumerate(_open_runs(taus, 0.1, 0.001)):
        assert np.all(r >= 0.02 - 1e-9) and len(r) == mod.pulses[j]


def test_remainder_without_the_half_bit_rounding_would_break_the_bound():
    """The bound is f_max t_min / 2, not f_max t_min: a command just under the minimum impulse
    bit per period, flown by a plain threshold at t_min, would lag by almost a full bit."""
    mod = PulseModulator([10.0], [0.05], 0.1, on_level=0.0)
    _, worst = _run(mod, np.full((50, 1), 4.9))  # 0.49 N s per period, bit 0.5 N s
    assert worst <= 1.0
    assert mod.pulses[0] > 40  # flown as minimum pulses, not held back


def test_schmitt_trigger_hysteresis():
    s = SchmittTrigger(2.0, 1.0)
    seq = [0.5, 1.9, 2.0, 1.5, 1.1, 1.0, 1.5, 2.5, 0.0]
    armed = [bool(s.update([x])[0]) for x in seq]
    assert armed == [False, False, True, True, True, False, False, True, False]
    with pytest.raises(ValueError):
        SchmittTrigger(1.0, 2.0)


def test_noise_inside_the_deadband_fires_no_pulse(sim):
    """A zero-mean noisy base wrench (as sensor noise through the control law gives) allocated
    and modulated: the deadband keeps every valve shut; without it the same commands fire."""
    rng = np.random.default_rng(4)
    alloc = ThrusterAllocator(sim)
    forces = []
    for _ in range(300):
        a = alloc.allocate(rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.1, 0.1, 3))
        forces.append(a.forces)
    forces = np.array(forces)
    mod = PulseModulator.for_layout(sim)
    assert forces.max() < mod.trigger.on.min()  # the premise: the noise stays inside the band
    taus, _ = _run(mod, forces)
    assert mod.pulses.sum() == 0 and np.all(taus == 0)
    np.testing.assert_allclose(mod.dropped_impulse, mod.commanded_impulse)
    bare = PulseModulator.for_layout(sim, on_level=0.0)
    _run(bare, forces)
    assert bare.pulses.sum() > 5  # the test can fail: without a deadband the noise fires pulses


def test_deadband_accounting_and_bound_across_arming():
    mod = PulseModulator([22.0], [0.02], 0.1, on_level=4.0, off_level=2.0)
    cmds = np.r_[np.full(20, 3.0), np.full(20, 5.0), np.full(20, 2.5), np.full(20, 1.5), np.full(20, 3.5)][:, None]
    _, worst = _run(mod, cmds)
    assert worst <= 1.0 + 1e-9
    # dropped: the first 20 (never armed) and the last 40 (disarmed at 1.5, not re-armed by 3.5)
    assert mod.dropped_impulse[0] == pytest.approx((20 * 3.0 + 20 * 1.5 + 20 * 3.5) * 0.1)
    gap = mod.commanded_impulse - mod.realized_impulse
    assert abs(gap[0] - mod.dropped_impulse[0]) <= mod.bound[0] + 1e-12


def test_modulator_rejects_bad_input():
    mod = PulseModulator([22.0, 22.0], 0.02, 0.1)
    with pytest.raises(ThrusterCommandError):
        mod.step([np.nan, 0.0])
    with pytest.raises(ThrusterCommandError):
        mod.step([23.0, 0.0])
    with pytest.raises(ThrusterCommandError):
        mod.step([1.0])
    with pytest.raises(ValueError):
        PulseModulator([22.0], 0.2, 0.1)  # t_min above the period
    with pytest.raises(ValueError):
        PulseModulator([22.0], 0.0205, 0.1, resolution=0.001)  # not a multiple


# --------------------------------------------------------------------------------------------
# the README's offline replay (examples/thrusters_offline.py)


def _example():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "thrusters_offline.py"
    spec = importlib.util.spec_from_file_location("thrusters_offline", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_offline_replay_of_a_logged_command(tmp_path, sim, capsys):
    from orbitgrasp.analysis.logio import write_log

    t = np.arange(0, 20.0, 0.01)
    f = np.tile([2.0, -1.0, 0.5], (len(t), 1))
    tau = np.tile([0.0, 0.0, 5.0], (len(t), 1))
    tau[:, 0] = 3.0 * np.sin(0.5 * t)
    write_log(tmp_path / "log.parquet", {"t": t, "post_grasp": (t > 10).astype(float), "cmd_base_force": f,
                                         "cmd_base_torque": tau}, {"scenario": "synthetic"})
    ex = _example()
    r = ex.replay(tmp_path, "sim", deadband=0.0)
    assert r["periods"] == 199 and r["saturated_periods"] == 0
    assert np.all(r["allocation_error_max"] < 1e-5)
    # per wrench axis the accumulated error is at most |B| times the per-thruster bound
    per_axis = np.abs(sim.B) @ np.full(sim.count, r["tracking_bound_Ns"])
    assert np.all(r["accumulated_impulse_error_max"] <= per_axis + 1e-9)
    assert r["pulses"] > 0 and r["dropped_impulse_Ns"] == 0
    assert abs(r["propellant_pulsed_kg"] - r["propellant_allocated_kg"]) <= sim.count * 0.22 / (220 * 9.80665) + 1e-12
    assert ex.main([str(tmp_path / "nothing")]) == 2
    assert "no log.parquet" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# properties over generated layouts and command sequences

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    f_max=st.floats(0.5, 50.0),
    t_min_steps=st.integers(1, 40),
    extra_steps=st.integers(0, 200),
    quantized=st.booleans(),
    data=st.data(),
)
def test_modulator_bound_and_minimum_on_time_hold_for_any_commands(f_max, t_min_steps, extra_steps, quantized, data):
    dt = 0.001
    t_min, T = t_min_steps * dt, (t_min_steps + extra_steps) * dt
    mod = PulseModulator([f_max], [t_min], T, resolution=dt if quantized else None, on_level=0.0)
    fracs = data.draw(st.lists(st.one_of(st.just(0.0), st.just(1.0), st.floats(0.0, 1.0)), min_size=1, max_size=120))
    taus, worst = _run(mod, np.array(fracs)[:, None] * f_max)
    assert worst <= 1.0 + 1e-9
    _check_on_times(mod, taus)
    if quantized:
        for r in _open_runs(taus, T, dt):
            assert np.all(r >= t_min - 1e-9) and len(r) == mod.pulses[0]


SIM16 = load_layout("sim")


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(keep=st.lists(st.booleans(), min_size=16, max_size=16), tilt=st.floats(0.0, 0.6), seed=st.integers(0, 2**16))
def test_layout_check_accepts_exactly_the_positively_spanning_layouts(keep, tilt, seed):
    """The default layout with thrusters removed and directions tilted at random: either
    accepted, and then every signed axis is in the cone of B's columns, or refused naming an
    axis along which it gives no thrust or less than AUTHORITY_TOLERANCE of its trivial bound
    (both by an independent LP; a tiny tilt can give such a sliver)."""
    idx = [i for i, k in enumerate(keep) if k]
    if not idx:
        return
    rng = np.random.default_rng(seed)
    base = _subset(SIM16, idx)
    dirs = base.directions + tilt * rng.normal(size=base.directions.shape)
    lay = ThrusterLayout(base.names, base.positions, dirs, base.max_force, base.min_on_time, base.valve_period, base.isp)
    axes = [np.eye(6)[i] * sgn for i in range(6) for sgn in (1.0, -1.0)]
    try:
        check_layout(lay)
    except ThrusterLayoutError as exc:
        e = exc.direction
        if e is None:  # no LP method could solve this (near-degenerate) layout: the documented refusal
            assert "a layout whose authority can be computed" in str(exc) and exc.axis is None
            return
        if _in_cone(lay.B, e):
            k = int(np.flatnonzero(e)[0])
            c = np.r_[np.zeros(lay.count), -1.0]
            res = linprog(c, A_eq=np.hstack([lay.B, -e[:, None]]), b_eq=np.zeros(6),
                          bounds=[(0, f) for f in lay.max_force] + [(0, None)], method="highs-ipm")
            assert res.status == 0
            assert -res.fun <= 2 * AUTHORITY_TOLERANCE * (np.abs(lay.B[k]) @ lay.max_force) + 1e-9
    else:
        assert all(_in_cone(lay.B, e) for e in axes)
