"""Campaigns: many missions that differ in gains, client parameters, spin or controller variant
(paper Sec. IV-C, Figs. 2 and 7), run on a local process pool or a Dask cluster.

A campaign file (TOML)::

    name = "uncertainty"
    scenario = "sim"                  # bundled name, or a path relative to this file
    duration_s = 130.0                # optional: overrides the scenario's simulation length
    [vary]
    variant = ["unified"]             # controller variants (orbitgrasp.control.variants.VARIANTS),
                                      # combinable with '+', e.g. "parallel-posture+no-force-qp"
    gain_scale = [0.3, 0.6, 1.0]      # all gains of both phases times this factor
    client_spin_rate_deg_s = [2.865]
    client_spin_axis = [[0, 1, 0]]    # client body axes
    [vary.client_uncertainty]         # plant-side client errors; the controller keeps the nominal
    samples = 30
    max_relative = 0.2                # mass, principal moments and CoM (relative to the grasp lever)
    seed = 1
    [overrides]                       # merged into the scenario before anything varies
    simulation = { log_every = 20 }

Cases are the Cartesian product of the listed axes and the uncertainty samples. Each finished
case is written at once to ``DIR/cases/<id>.json`` (atomic rename), so an interrupted campaign
loses nothing and running it again skips the finished cases. ``DIR/cases.csv`` and
``DIR/cases.parquet`` hold one row per case: its parameters, status, error (if any), and the
metrics under the names of ``metrics.json``.

Execution uses a :class:`concurrent.futures.Executor`: a local ``ProcessPoolExecutor`` by
default, or a Dask cluster's executor (``Client.get_executor()``) with ``--dask ADDRESS`` /
``--dask local`` (a cluster on this machine without any HTTP server: studies/dask_cluster.py): the
same code path either way.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import logging
import os
import signal
import tomllib
import traceback
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import AfterValidator, Field, ValidationError

from ..control.variants import VARIANTS
from ..errors import OrbitgraspError, ScenarioError, Terminated
from ..schema import Positive
from ..schema import Strict as _Strict


class Uncertainty(_Strict):
    """Plant-side client errors: the plant flies a perturbed client, the controller keeps the nominal one."""

    samples: Annotated[int, Field(ge=1, le=100000)] = Field(description="number of seeded samples (cases)")
    max_relative: Annotated[float, Field(ge=0, lt=0.9)] = Field(
        0.2, description="each relative error uniform in [-max_relative, max_relative]: mass, the three "
                         "principal moments, and the CoM offset relative to the grasp lever")
    seed: int = Field(0, description="seed of the samples (the same seed gives the same cases)")


def _check_variant(v: str) -> str:
    parts = v.split("+")
    bad = [p for p in parts if p not in VARIANTS]
    if bad:
        raise ValueError(f"unknown variant {bad[0]!r}: one of {', '.join(VARIANTS)}, or several joined by '+'")
    return v


Variant = Annotated[str, AfterValidator(_check_variant)]


class Vary(_Strict):
    """What varies: every combination of the lists below (times the uncertainty samples) is a case."""

    variant: list[Variant] = Field(["unified"], description="controller variants (control/variants.py), combinable with '+'")
    gain_scale: list[Positive] = Field([1.0], description="all gains of both phases times this factor (Fig. 7 a, b)")
    client_spin_rate_deg_s: list[Annotated[float, Field(ge=0)]] | None = Field(
        None, description="client spin rates (none: the scenario's initial.client_spin_rate_deg_s)")
    client_spin_axis: list[Annotated[list[float], Field(min_length=3, max_length=3)]] | None = Field(
        None, description="client spin axes, client body axes (none: the scenario's)")
    client_uncertainty: Uncertainty | None = Field(None, description="client parameter errors (Fig. 7 c)")
    sensors: list[Literal["scenario", "flight"]] | None = Field(
        None, description="the scenario's own [sensors], or the flight-like sensors and estimators of [sensors.flight] "
                          "(defaults, or the scenario's table; seeded per uncertainty sample) (none: the scenario's)")


class CampaignSpec(_Strict):
    """A campaign file."""

    name: str = Field(description="names the default output folder runs/campaign-<name>")
    scenario: str = Field(description="base scenario: a file relative to the campaign file, or a bundled name")
    description: str = ""
    duration_s: Positive | None = Field(None, description="overrides the scenario's simulation.duration_s")
    engine: Literal["mujoco", "basilisk"] | None = Field(
        None, description="overrides the scenario's simulation.engine; every case builds its own simulation in its worker "
                          "(Basilisk scenes do not pickle)")
    vary: Vary = Vary()
    overrides: dict = Field({}, description="merged into the scenario before anything varies, e.g. "
                                            "simulation = { log_every = 20 }")


@dataclasses.dataclass(frozen=True)
class Campaign:
    spec: CampaignSpec
    source: Path
    scenario_path: str

    @property
    def name(self) -> str:
        return self.spec.name


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file (errors name the file and the field)."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(str(path), "", "no such campaign file")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "", f"not valid TOML: {exc}") from None
    try:
        spec = CampaignSpec.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        msg = "unknown key (a typo?)" if err.get("type") == "extra_forbidden" else err.get("msg", "invalid")
        raise ScenarioError(str(path), ".".join(str(x) for x in err.get("loc", ())), msg) from None
    scen = spec.scenario
    cand = path.parent / scen
    scenario_path = str(cand) if cand.is_file() else scen
    from ..scenario import bundled_scenario

    if not cand.is_file() and not Path(scen).is_file() and bundled_scenario(scen) is None:
        raise ScenarioError(str(path), "scenario", f"{scen!r} is neither a scenario file next to the campaign file "
                                                   "nor a bundled scenario ('sim', 'hil')")
    camp = Campaign(spec, path, scenario_path)
    # fail early, before any worker starts, if the base scenario does not load
    from ..scenario import load_scenario

    load_scenario(scenario_path, _base_overrides(camp))
    return camp


def _base_overrides(c: Campaign) -> dict:
    over = json.loads(json.dumps(c.spec.overrides))
    if c.spec.duration_s is not None:
        over.setdefault("simulation", {})["duration_s"] = c.spec.duration_s
    if c.spec.engine is not None:
        over.setdefault("simulation", {})["engine"] = c.spec.engine
    return over


def cases(c: Campaign) -> list[dict]:
    """Every case of a campaign: a dict of its parameters with a stable ``id``."""
    v = c.spec.vary
    rates = v.client_spin_rate_deg_s or [None]
    axes = v.client_spin_axis or [None]
    sensing = v.sensors or [None]
    unc = v.client_uncertainty
    samples: list[dict | None] = [None]
    if unc is not None:
        rng = np.random.default_rng(unc.seed)
        a = unc.max_relative
        samples = []
        for k in range(unc.samples):
            d = rng.uniform(-a, a, size=7)
            samples.append({"sample": k, "mass_rel": float(d[0]), "inertia_rel": [float(x) for x in d[1:4]],
                            "com_rel": [float(x) for x in d[4:7]]})
    out = []
    base = json.dumps({"scenario": c.spec.scenario, "overrides": _base_overrides(c)}, sort_keys=True)
    for variant, scale, rate, axis, sens, smp in itertools.product(v.variant, v.gain_scale, rates, axes, sensing, samples):
        p = {"variant": variant, "gain_scale": float(scale)}
        if sens is not None:
            p["sensors"] = sens
        if rate is not None:
            p["client_spin_rate_deg_s"] = float(rate)
        if axis is not None:
            p["client_spin_axis"] = [float(x) for x in axis]
        if smp is not None:
            p.update(smp)
        p["id"] = case_id(p, base)
        out.append(p)
    return out


def case_id(params: dict, base: str = "") -> str:
    """Stable id of a case: its parameters and the campaign's base (scenario, overrides,
    duration), so that editing the campaign file never resumes into stale results."""
    key = base + json.dumps({k: v for k, v in params.items() if k != "id"}, sort_keys=True)
    h = hashlib.sha1(key.encode()).hexdigest()[:10]
    label = f"{params['variant']}-g{params['gain_scale']:.2f}"
    if params.get("sensors") == "flight":
        label += "-flight"
    if "sample" in params:
        label += f"-s{params['sample']:03d}"
    return f"{label}-{h}"


def uncertainty_table(client, params: dict) -> dict:
    """The sample's client errors as a scenario's ``[plant.client]`` table: mass and principal
    moments times ``1 + rel``, the CoM moved by ``com_rel`` times the grasp lever (the distance of
    the grasp point from the CoM). Empty without errors. ``client``: the nominal description."""
    if "mass_rel" not in params:
        return {}
    body = client.body
    lever = max(float(np.linalg.norm(client.grasp_translation)), 1e-3)
    return {
        "mass_kg": float(body.mass * (1 + params["mass_rel"])),
        "principal_moi_kg_m2": [float(x) for x in np.diag(body.inertia) * (1 + np.asarray(params["inertia_rel"]))],
        "com_offset_m": [float(x) for x in body.com + np.asarray(params["com_rel"]) * lever],
    }


def perturbed_client(client, params: dict):
    """The plant's client of a sample (:func:`uncertainty_table` applied to ``client``); raises
    :class:`~orbitgrasp.errors.DescriptionError` for an inertia no rigid body has."""
    from ..model.description import RigidBody

    table = uncertainty_table(client, params)
    if not table:
        return client
    # the whole inertia tensor: I_ij sqrt((1 + d_i)(1 + d_j)), which is the table's principal
    # moments for a diagonal one (a scenario's client) and keeps the products of inertia of a full one
    s = np.sqrt(1 + np.asarray(params["inertia_rel"], dtype=float))
    new = RigidBody(table["mass_kg"], np.array(table["com_offset_m"]), client.body.inertia * np.outer(s, s))
    new.check("perturbed client (an inertia sample that no rigid body has)")  # DescriptionError
    return dataclasses.replace(client, body=new)


def run_case(scenario_path: str, base_overrides: dict, params: dict) -> dict:
    """Run one case in this process; never raises: failures come back as a row with the error."""
    import time

    t0 = time.perf_counter()
    row = {k: (json.dumps(v) if isinstance(v, list) else v) for k, v in params.items()}
    try:
        from ..control.unified import UnifiedController
        from ..mission import run_mission
        from ..scenario import load_scenario, merge

        over = dict(base_overrides)
        init = {}
        if "client_spin_rate_deg_s" in params:
            init["client_spin_rate_deg_s"] = params["client_spin_rate_deg_s"]
        if "client_spin_axis" in params:
            init["client_spin_axis"] = params["client_spin_axis"]
        variant = params["variant"]
        parts = set(variant.split("+"))  # e.g. "parallel-posture+no-force-qp"
        if "pulsed" in parts:  # (first: no-force-qp and no-torque-qp win over its [qp])
            from ..control.variants import pulsed_overrides

            over = merge(over, pulsed_overrides())
        if "no-force-qp" in parts:
            over = merge(over, {"qp": {"force": False}})
        if "no-torque-qp" in parts:
            over = merge(over, {"qp": {"torque": False}})
        if init:
            over = merge(over, {"initial": init})
        if params.get("sensors") == "flight":  # the sensors axis: flight-like sensing, its noise seeded per sample
            over = merge(over, {"sensors": {"flight": {"seed": int(params.get("sample", 0))}}})
        sc = load_scenario(scenario_path, over)
        table = uncertainty_table(sc.client, params)
        if table:  # the plant's client, as a scenario's [plant.client] would give it
            sc = load_scenario(scenario_path, merge(over, {"plant": {"client": table}}))
        scale = params["gain_scale"]
        if scale != 1.0:
            sc = dataclasses.replace(sc, gains_approach=sc.gains_approach.scaled(scale), gains_post=sc.gains_post.scaled(scale))
        if "thrusters-only" in parts:
            sc = dataclasses.replace(sc, servicer=sc.servicer.with_wheels_locked())
        laws = parts & {"free-floating", "parallel-posture"}
        if len(laws) > 1:
            raise ValueError("free-floating and parallel-posture cannot be combined")
        cfg_variant = laws.pop() if laws else "unified"
        ctrl = UnifiedController.from_scenario(sc, variant=cfg_variant)
        res = run_mission(sc, controller=ctrl)  # (the scenario's engine: its plant is built here, in the worker)
        row.update({k: v for k, v in res.metrics.items() if not isinstance(v, (dict, list))})
        row["status"] = "ok"
        row["error"] = ""
    except Exception as exc:  # a failed case records its error; the campaign goes on
        row["status"] = "failed"
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["traceback"] = traceback.format_exc(limit=5)
    row["case_wall_time_s"] = time.perf_counter() - t0
    return row


def _write_row(out: Path, row: dict) -> None:
    from ..runio import write_text

    d = out / "cases"
    d.mkdir(parents=True, exist_ok=True)
    write_text(d / f"{row['id']}.json", json.dumps(row, default=_json_default, indent=1))


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.bool_):
        return bool(x)
    raise TypeError(type(x))


def finished_rows(out: Path) -> dict[str, dict]:
    d = Path(out) / "cases"
    rows = {}
    if d.is_dir():
        for f in sorted(d.glob("*.json")):
            try:
                r = json.loads(f.read_text())
            except (OSError, json.JSONDecodeError):
                continue  # a torn file: the case runs again
            rows[r["id"]] = r
    return rows


def write_tables(out: Path, order: list[str] | None = None) -> list[dict]:
    """Rebuild ``cases.csv`` and ``cases.parquet`` from the per-case files."""
    import csv

    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = finished_rows(out)
    ids = [i for i in (order or sorted(rows)) if i in rows]
    table = [rows[i] for i in ids]
    for r in table:
        r.pop("traceback", None)
    keys: list[str] = []
    for r in table:
        for k in r:
            if k not in keys:
                keys.append(k)
    with open(Path(out) / "cases.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in table:
            w.writerow({k: r.get(k) for k in keys})
    cols = {}
    for k in keys:
        vals = [r.get(k) for r in table]
        if all(v is None or isinstance(v, bool) for v in vals):
            cols[k] = pa.array(vals, type=pa.bool_())
        elif all(v is None or isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            cols[k] = pa.array([None if v is None else float(v) for v in vals], type=pa.float64())
        else:
            cols[k] = pa.array([None if v is None else str(v) for v in vals], type=pa.string())
    pq.write_table(pa.table(cols), Path(out) / "cases.parquet")
    return table


def _pool_worker_init() -> None:
    """In each pool worker: leave Ctrl-C to the parent (it stops the pool), die on SIGTERM and SIGHUP
    without Python's clean-up, and (Linux) when the parent dies without a chance to stop the pool."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the parent's stop_pool still ends the workers
        pass


def stop_pool(ex: ProcessPoolExecutor) -> None:
    """Stop a process pool at once: cancel what has not started, terminate the workers (a running
    case is lost; the finished ones are on disk) and wait until they are gone."""
    procs = list(getattr(ex, "_processes", {}).values())  # (no public API lists the workers)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=3)
        if p.is_alive():
            p.kill()
            p.join(timeout=1)
    ex.shutdown(wait=False, cancel_futures=True)


DASK_CONNECT_TIMEOUT_S = 5.0


def make_executor(dask: str | None, workers: int | None, verbose: bool = False):
    """``(executor, close)``: a process pool, or a Dask cluster's concurrent.futures executor.

    ``close(abort=False)`` releases it; ``close(abort=True)`` (on Ctrl-C, SIGTERM) stops the
    pool's workers at once instead of waiting for the running cases.

    Raises:
        OrbitgraspError: ``workers`` below 1, ``--dask`` without dask installed, or a scheduler
            that does not answer within :data:`DASK_CONNECT_TIMEOUT_S`.
    """
    if workers is not None and workers < 1:
        raise OrbitgraspError(f"--workers {workers}: expected a number of worker processes >= 1")
    if dask is None:
        ex = ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1, initializer=_pool_worker_init)

        def close_pool(abort: bool = False):
            stop_pool(ex) if abort else ex.shutdown()

        return ex, close_pool
    try:
        from dask.distributed import Client
    except ImportError:
        raise OrbitgraspError(f"--dask {dask}: needs dask.distributed, which is not installed "
                              "(pip install 'orbitgrasp[campaign]'; or run without --dask on a local process pool)") from None
    quiet = logging.INFO if verbose else logging.WARNING
    for name in ("distributed", "bokeh", "tornado"):
        logging.getLogger(name).setLevel(quiet)
    if dask == "local":
        # no HTTP server at all (no dashboard, no health/metrics port), worker logs at WARNING
        from .dask_cluster import local_cluster

        cluster = local_cluster(workers or os.cpu_count() or 1, silence_logs=quiet)
        client = Client(cluster)

        def close(abort: bool = False):
            client.close()
            cluster.close()
    else:
        try:
            client = Client(dask, timeout=DASK_CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as exc:
            raise OrbitgraspError(f"--dask {dask}: no Dask scheduler answered within {DASK_CONNECT_TIMEOUT_S:.0f} s "
                                  f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'no reply'})") from None

        def close(abort: bool = False):
            client.close()
    return client.get_executor(pure=False), close


def run_campaign(c: Campaign, out: str | Path, executor: Executor | None = None, progress=None,
                 retry_failed: bool = False) -> list[dict]:
    """Run every unfinished case of ``c``; return the table (one dict per case, in case order)."""
    from ..runio import ensure_folder, mark

    out = ensure_folder(Path(out))
    (out / "campaign.toml").write_text(c.source.read_text())
    all_cases = cases(c)
    order = [p["id"] for p in all_cases]
    done = finished_rows(out)
    todo = [p for p in all_cases if p["id"] not in done or (retry_failed and done[p["id"]].get("status") != "ok")]
    own = executor is None
    if own:
        executor, close = make_executor(None, None)
    base = _base_overrides(c)
    mark(out, "incomplete: running")
    try:
        futures = {executor.submit(run_case, c.scenario_path, base, p): p for p in todo}
        for k, fut in enumerate(as_completed(futures), 1):
            p = futures[fut]
            try:
                row = fut.result()
            except Exception as exc:  # the worker itself died
                row = {**p, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}
            _write_row(out, row)
            if progress is not None:
                progress(k, len(todo), row)
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP: keep what finished, say why it stopped
        if own:
            close(abort=True)
            own = False
        write_tables(out, order)
        mark(out, "incomplete: terminated" if isinstance(exc, Terminated) else "incomplete: interrupted")
        raise
    finally:
        if own:
            close()
    table = write_tables(out, order)
    mark(out, "complete")
    return table


SUMMARY_LEGEND = ("'unsettled': captured, but the joints did not stay below 0.1 deg/s by the end of the case; "
                  "'-': not measured (no capture, the case failed, or not varied)")


def summary(table: list[dict], keys=None) -> str:
    """The campaign's table as text, one row per case (see :data:`SUMMARY_LEGEND`)."""
    keys = keys or ["variant", "gain_scale", "sample", "status", "captured", "approach_max_ee_position_error_m",
                    "approach_max_ee_orientation_error_deg", "post_grasp_settling_time_s",
                    "post_grasp_max_force_ratio", "post_grasp_max_torque_ratio"]
    keys = [k for k in keys if any(k in r for r in table)]

    def fmt(r, k):
        v = r.get(k)
        if k == "post_grasp_settling_time_s" and r.get("captured") is True and (
                v is None or isinstance(v, float) and not math.isfinite(v)):
            return "unsettled"
        if isinstance(v, float):
            return "-" if not math.isfinite(v) else f"{v:.3g}"
        return "-" if v is None else str(v)

    w = {k: max(len(k), *(len(fmt(r, k)) for r in table)) for k in keys}
    lines = ["  ".join(k.ljust(w[k]) for k in keys)]
    for r in table:
        lines.append("  ".join(fmt(r, k).ljust(w[k]) for k in keys))
    return "\n".join(lines)
