"""A run's verdict against the paper's claims: one pass/fail line per claim.

The claims (paper Sec. IV, Table III; /docs/assumptions.md for what the paper leaves open):

* Table III (the scenario's own column, ``sim`` or ``hil`` only): the approach's maximum
  end-effector position and orientation errors, the maximum joint tracking error and the
  post-grasp settling time are at most the paper's values;
* the client is captured;
* with the interaction-force QP (eqs. 19-22), ``|F_c,i| <= 1.03 F_c,max,i`` for every component
  after the grasp ("exceeded by no more than 3 %", Sec. IV-C), forces and torques apart;
* with the torque QP (eqs. 23-25), the approach's base torque goes to the wheels
  (thrusters below :data:`APPROACH_THRUSTER_FRACTION` of ``tau_b,max``) and the post-grasp
  thruster torque stays within ``tau_b,max`` (on/off thrusters: the torque averaged over each
  valve period, ``thruster_torque_period_max_Nm``; a single open valve gives its full torque);
* configuration safety (Table I, T2; Sec. IV-B: the collision risk of Fig. 2 mitigated): no
  unplanned contact, and every pair of bodies at least the scenario's clearance margin apart
  (``[contact] clearance_margin_m``) throughout the run;
* stabilization (Table I, post-grasp; Sec. I: "the damping of the client's momentum"): the
  grasped stack at rest by the end of the run (``post_grasp_stack_settled``).

A claim that does not apply to the run (its QP switched off, no capture, a scenario the paper
has no column for) is reported as ``n/a``, never as a pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .metrics import PAPER_TABLE_III

FORCE_RATIO_CLAIM = 1.03  # Sec. IV-C: the threshold exceeded by no more than 3 %
APPROACH_THRUSTER_FRACTION = 1e-3  # "redistributed completely to the wheels", of tau_b,max
_TOL = 1e-9


@dataclass(frozen=True)
class Check:
    """One claim: ``passed`` is True, False, or None (the claim does not apply: ``why``)."""

    claim: str
    value: float | None
    limit: float | None
    unit: str
    passed: bool | None
    why: str = ""

    @property
    def word(self) -> str:
        return {True: "PASS", False: "FAIL", None: "n/a"}[self.passed]


def _num(v) -> float | None:
    if v is None or isinstance(v, bool):
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _at_most(claim, value, limit, unit, why_missing="not measured") -> Check:
    v = _num(value)
    if limit is None:
        return Check(claim, v, None, unit, None, "no limit")
    if v is None:
        return Check(claim, None, limit, unit, None if value is None and why_missing else False, why_missing)
    return Check(claim, v, limit, unit, v <= limit * (1 + _TOL) + _TOL)


def paper_verdict(metrics: dict, scenario_name: str, tau_b_max=None,
                  force_qp: bool = True, torque_qp: bool = True) -> list[Check]:
    """The checks of the module docstring for one run's ``metrics`` (the keys of metrics.json);
    ``tau_b_max`` (Nm, per base axis) from the scenario's ``qp.tau_b_max_Nm``."""
    m = metrics
    captured = bool(m.get("captured"))
    checks = [Check("client captured", None, None, "", captured, "" if captured else str(m.get("outcome", "")))]
    paper = PAPER_TABLE_III.get(scenario_name, {})
    rows = [("approach_max_ee_position_error_m", "approach EE position error <= Table III", "m"),
            ("approach_max_ee_orientation_error_deg", "approach EE orientation error <= Table III", "deg"),
            ("approach_max_joint_tracking_error_deg", "approach joint tracking error <= Table III", "deg"),
            ("post_grasp_settling_time_s", "post-grasp settling time <= Table III", "s")]
    for key, claim, unit in rows:
        if key not in paper:
            checks.append(Check(claim, _num(m.get(key)), None, unit, None, f"the paper has no '{scenario_name}' column"))
        elif key == "post_grasp_settling_time_s":
            if not captured:
                checks.append(Check(claim, None, paper[key], unit, None, "no capture"))
            else:  # captured but never settled: a failure, unless the run ended too early to tell
                v = _num(m.get(key))
                after = (_num(m.get("sim_time_s")) or 0.0) - (_num(m.get("capture_time_s")) or 0.0)
                if v is None and after < paper[key]:
                    checks.append(Check(claim, None, paper[key], unit, None,
                                        f"not settled when the run ended {after:.3g} s after the grasp"))
                else:
                    checks.append(Check(claim, v, paper[key], unit, v is not None and v <= paper[key],
                                        "" if v is not None else "not settled by the end of the run"))
        else:
            checks.append(_at_most(claim, m.get(key), paper[key], unit))
    for key, claim in (("post_grasp_max_force_ratio", "max |F_c| / F_c,max (force) <= 1.03"),
                       ("post_grasp_max_torque_ratio", "max |F_c| / F_c,max (torque) <= 1.03")):
        if not force_qp:
            checks.append(Check(claim, _num(m.get(key)), FORCE_RATIO_CLAIM, "", None, "force QP off"))
        elif not captured:
            checks.append(Check(claim, None, FORCE_RATIO_CLAIM, "", None, "no capture"))
        else:
            checks.append(_at_most(claim, m.get(key), FORCE_RATIO_CLAIM, ""))
    tau = None if tau_b_max is None else max(float(x) for x in tau_b_max)
    if not torque_qp:
        checks.append(Check("approach thruster torque ~ 0 (to the wheels)", _num(m.get("approach_max_thruster_torque_Nm")),
                            None, "Nm", None, "torque QP off"))
        checks.append(Check("post-grasp thruster torque <= tau_b,max", _num(m.get("post_grasp_max_thruster_torque_Nm")),
                            tau, "Nm", None, "torque QP off"))
    else:
        checks.append(_at_most("approach thruster torque ~ 0 (to the wheels)", m.get("approach_max_thruster_torque_Nm"),
                               None if tau is None else APPROACH_THRUSTER_FRACTION * tau, "Nm"))
        if captured and m.get("thruster_torque_period_max_Nm") is not None:
            # on/off thrusters: each valve gives 0 or f_max; the claim is on the mean over each
            # valve period (over the whole mission, approach included), as issue 17 states it
            checks.append(_at_most("thruster torque, valve-period mean <= tau_b,max", m.get("thruster_torque_period_max_Nm"),
                                   tau, "Nm"))
        elif captured:
            checks.append(_at_most("post-grasp thruster torque <= tau_b,max", m.get("post_grasp_max_thruster_torque_Nm"), tau, "Nm"))
        else:
            checks.append(Check("post-grasp thruster torque <= tau_b,max", None, tau, "Nm", None, "no capture"))
    collision = m.get("collision")
    checks.append(Check("no unplanned contact", None, None, "", not collision and m.get("outcome") != "collision",
                        "" if not collision else str(collision.get("text", collision) if isinstance(collision, dict) else collision)))
    margin = _num(m.get("clearance_margin_m"))
    if _num(m.get("min_clearance_m")) is None:
        checks.append(Check("bodies at least the clearance margin apart", None, margin, "m", None, "not measured"))
    else:
        checks.append(Check("bodies at least the clearance margin apart", _num(m["min_clearance_m"]), margin, "m",
                            margin is None or m["min_clearance_m"] >= margin,
                            f"closest: {m.get('min_clearance_pair', '')}"))
    if not captured:
        checks.append(Check("stack at rest by the end (stabilized)", None, None, "", None, "no capture"))
    elif "post_grasp_stack_settled" not in m:
        checks.append(Check("stack at rest by the end (stabilized)", None, None, "", None, "not measured"))
    else:
        settled = bool(m["post_grasp_stack_settled"])
        checks.append(Check("stack at rest by the end (stabilized)", _num(m.get("post_grasp_stack_settling_time_s")),
                            None, "s", settled, "" if settled else "not at rest within the run"))
    return checks


def overall(checks: list[Check]) -> str:
    """``PASS`` (every applicable claim holds), ``FAIL (k of n)`` or ``n/a``."""
    applicable = [c for c in checks if c.passed is not None]
    failed = [c for c in applicable if not c.passed]
    if not applicable:
        return "n/a"
    return "PASS" if not failed else f"FAIL ({len(failed)} of {len(applicable)} claims)"


def verdict_lines(checks: list[Check]) -> list[str]:
    """Plain-text lines, one per claim: ``PASS  claim  value (limit)``."""
    def f(v):
        return "-" if v is None else (f"{v:.3g}" if v == 0 or abs(v) >= 1e-3 else f"{v:.2e}")

    w = max(len(c.claim) for c in checks)
    out = []
    for c in checks:
        val = "" if c.value is None and c.limit is None else f"{f(c.value)} (limit {f(c.limit)}{' ' + c.unit if c.unit else ''})"
        why = f"  [{c.why}]" if c.why and c.passed is not True else ""
        out.append(f"{c.word:<4}  {c.claim.ljust(w)}  {val}{why}".rstrip())
    return out
