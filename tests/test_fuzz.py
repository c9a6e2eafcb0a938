"""Fuzz the scenario loader: every generated file either loads or fails with one ScenarioError
that names the file and a field (issue 8): never another exception, never a traceback."""

from __future__ import annotations

import copy
import math
import tomllib

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scenario_invariants import assert_physically_possible

from orbitgrasp.errors import ScenarioError
from orbitgrasp.scenario import Scenario, bundled_scenario, load_scenario

BASE = tomllib.loads(bundled_scenario("sim").read_text())
ARM = str(bundled_scenario("sim").parent.parent / "arms" / "caesar_like.urdf")
BASE["servicer"]["arm"]["file"] = ARM


def _paths(d, prefix=()):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))
        yield prefix + (k,)


PATHS = list(_paths(BASE))

values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.floats(-1e3, 1e3), max_size=9),
    st.lists(st.one_of(st.floats(allow_nan=True), st.text(max_size=3)), max_size=7),
    st.dictionaries(st.text(min_size=1, max_size=5), st.integers(), max_size=2),
)

mutation = st.tuples(st.sampled_from(["set", "delete", "add", "scale"]), st.sampled_from(PATHS), values,
                     st.floats(-3, 3, allow_nan=False))


def _apply(data, mut):
    op, path, value, factor = mut
    node = data
    for k in path[:-1]:
        if not isinstance(node, dict) or k not in node:
            return
        node = node[k]
    if not isinstance(node, dict):
        return
    key = path[-1]
    if op == "delete":
        node.pop(key, None)
    elif op == "add":
        node[key + "_typo"] = value if value is not None else 1
    elif op == "scale":
        v = node.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            node[key] = v * factor
        elif isinstance(v, list) and all(isinstance(x, (int, float)) for x in v):
            node[key] = [x * factor for x in v]
    elif value is not None:
        node[key] = value


COUNTS = {"loaded": 0, "rejected": 0}


@settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.lists(mutation, min_size=1, max_size=4))
def test_every_generated_file_loads_or_fails_cleanly(tmp_path, muts):
    data = copy.deepcopy(BASE)
    for m in muts:
        _apply(data, m)
    p = tmp_path / "fuzz.toml"
    try:
        p.write_text(tomli_w.dumps(data))
    except (TypeError, ValueError):
        return  # not representable in TOML (e.g. a None inside a list): nothing to load
    try:
        sc = load_scenario(p)
    except ScenarioError as exc:
        COUNTS["rejected"] += 1
        text = str(exc)
        assert str(p) in text and "\n" not in text
        assert exc.field or "TOML" in text or "file" in text
        return
    COUNTS["loaded"] += 1
    assert isinstance(sc, Scenario)
    assert all(math.isfinite(x) for x in sc.q0_arm) and sc.client.body.mass > 0
    assert_physically_possible(sc)  # what a loaded file satisfies, not only that it loaded


def test_fuzz_exercised_both_outcomes():
    # runs after the fuzz test in file order: both outcomes must have occurred
    assert COUNTS["rejected"] > 100 and COUNTS["loaded"] > 10, COUNTS
