"""Scenario files: bundled ones load; bad ones give one clear error naming the field."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from orbitgrasp.errors import ScenarioError
from orbitgrasp.scenario import bundled_scenario, load_scenario, merge, parse_scenario

SIM = tomllib.loads(bundled_scenario("sim").read_text())
SIM_DIR = bundled_scenario("sim").parent


def bad(over: dict, field: str, match: str):
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(merge(SIM, over), "bad.toml", SIM_DIR)
    assert exc.value.field.startswith(field), exc.value.field
    assert match in str(exc.value)
    assert "bad.toml" in str(exc.value)


def test_bundled_scenarios_load_in_si(sim, hil):
    assert sim.servicer.n == 7 and sim.servicer.r == 4
    assert hil.servicer.n == 7 and hil.servicer.r == 3
    assert sim.q0_arm[3] == pytest.approx(math.radians(132.0))
    assert np.linalg.norm(sim.client_twist0[3:]) == pytest.approx(math.radians(2.865))
    np.testing.assert_allclose(sim.gains_approach.K_De, [200, 200, 200, 125, 125, 125])
    assert sim.gains_post.K_Dn is None and sim.gains_post.dd_scale[4] == 25.0
    np.testing.assert_allclose(hil.gains_post.K_Dn, [20, 60, 10, 60, 10, 60, 7])


def test_load_by_path_and_overrides(tmp_path):
    p = tmp_path / "s.toml"
    text = bundled_scenario("sim").read_text().replace('file = "arms/caesar_like.urdf"', f'file = "{SIM_DIR.parent / "arms" / "caesar_like.urdf"}"')
    p.write_text(text)
    s = load_scenario(p, {"qp": {"force": False}})
    assert s.spec.qp.force is False


@pytest.mark.parametrize(
    "over, field, match",
    [
        ({"client": {"mass_kg": -350.0}}, "client.mass_kg", "greater than 0"),
        ({"client": {"mass_kg": "heavy"}}, "client.mass_kg", "number"),
        ({"client": {"principal_moi_kg_m2": [1.0, 1.0, 3.0]}}, "client.principal_moi_kg_m2", "triangle"),
        ({"servicer": {"base": {"principal_moi_kg_m2": [1.0, -1.0, 1.0]}}}, "servicer.base.principal_moi_kg_m2", "positive definite"),
        ({"client": {"mas_kg": 1.0}}, "client.mas_kg", "unknown key"),
        ({"initial": {"joint_angles_deg": [90.0, 60.0, 0.0, 179.0, 90.0, -90.0, 50.0]}}, "initial.joint_angles_deg[3]", "joint limits"),
        ({"initial": {"joint_angles_deg": [90.0, 60.0]}}, "initial.joint_angles_deg", "7 angles"),
        ({"gains": {"approach": {"K_De": [200.0, -1.0, 200.0, 125.0, 125.0, 125.0]}}}, "gains.approach.K_De", "non-negative"),
        ({"gains": {"approach": {"K_Pn": [1.0, 2.0]}}}, "gains.approach.K_Pn", "7 entries"),
        ({"qp": {"F_c_max": [10.0, 10.0, 10.0, 7.0, 7.0, float("nan")]}}, "qp.F_c_max", "finite"),
        ({"initial": {"client_grasp_position_m": [100.0, 0.0, 0.0]}}, "initial.client_grasp_position_m", "reach"),
        ({"servicer": {"arm": {"file": "arms/nope.urdf"}}}, "servicer.arm.file", "not found"),
        ({"initial": {"client_spin_axis": [0.0, 0.0, 0.0]}}, "initial.client_spin_axis", "zero vector"),
    ],
)
def test_bad_fields_name_the_field(over, field, match):
    bad(over, field, match)


def test_missing_field():
    data = {k: v for k, v in SIM.items() if k != "qp"}
    with pytest.raises(ScenarioError, match="required field is missing") as exc:
        parse_scenario(data, "x.toml", SIM_DIR)
    assert exc.value.field == "qp"


def test_not_toml_and_missing_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("name = \n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(p)
    with pytest.raises(ScenarioError, match="no such scenario"):
        load_scenario(tmp_path / "nope.toml")


def test_absurd_sizes_are_rejected_before_building_anything():
    """Found by the fuzzer: 200,000 wheels crashed the process while building the model."""
    bad({"servicer": {"wheels": {"count": 200000}}}, "servicer.wheels.count", "less than or equal to 64")
