"""The 3-D replay, the snapshot stills and the one-page report of a run folder.

One short SIM run (1 s, no grasp) is written once for the module; the functions under test
read it. A browser test opens replay.html and report.html in headless Chromium when it is
installed (skipped otherwise) and checks for JavaScript errors.
"""

from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import mujoco
import numpy as np
import pytest

from orbitgrasp.analysis.logio import read_log
from orbitgrasp.viz.replay import (arrow_scale, decode_payload, read_replay_payload, replay_frames,
                                        write_replay)
from orbitgrasp.viz.report import write_report
from orbitgrasp.viz.scene3d import load_scene_mesh, poses_from_snapshot, site_pose
from orbitgrasp.viz.snapshots import write_snapshots
from orbitgrasp.cli import main

CHROMIUM = Path("/usr/bin/chromium")
# an attribute (src, href, srcset, action, poster, data) or CSS url()/@import pointing off the page
EXTERNAL = re.compile(r"""(?:\b(?:src|href|srcset|action|poster|data)\s*=\s*["']?\s*|url\(\s*["']?|@import\s+["']?)"""
                      r"""(?:https?:|ftp:)?//""", re.IGNORECASE)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "run"
    assert main(["run", "sim", "--out", str(out), "--duration", "1.0", "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def written(run_dir):
    replay = write_replay(run_dir)
    snaps = write_snapshots(run_dir)
    report = write_report(run_dir)  # last: it embeds the others
    return replay, snaps, report


def scene_bodies(run_dir: Path) -> list[str]:
    m = mujoco.MjModel.from_xml_string((run_dir / "scene.xml").read_text())
    return [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, m.nbody)]


def png_info(path: Path) -> tuple[int, int, dict]:
    """Width, height and tEXt chunks of a PNG file (fails if it is not one)."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    pos, text, size = 8, {}, None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        chunk = data[pos + 8:pos + 8 + n]
        crc = struct.unpack(">I", data[pos + 8 + n:pos + 12 + n])[0]
        assert zlib.crc32(kind + chunk) == crc, f"{path}: bad CRC in {kind!r}"
        if kind == b"IHDR":
            size = struct.unpack(">II", chunk[:8])
        elif kind == b"tEXt":
            k, v = chunk.split(b"\0", 1)
            text[k.decode("latin-1")] = v.decode("latin-1")
        pos += 12 + n
        if kind == b"IEND":
            break
    assert size is not None
    return size[0], size[1], text


# ---------------------------------------------------------------- replay


def test_replay_frames_are_the_logged_poses(run_dir):
    fr = replay_frames(run_dir)
    poses, _ = read_log(run_dir / "bodies.parquet")
    F = len(poses["t"])
    assert len(fr["t"]) == F and fr["positions"].shape == (F, len(fr["bodies"]), 3)
    assert set(scene_bodies(run_dir)) <= set(fr["bodies"])
    for i, b in enumerate(fr["bodies"]):
        np.testing.assert_array_equal(fr["positions"][:, i], poses[f"{b}.p"].astype(np.float32))
        np.testing.assert_array_equal(fr["quaternions"][:, i], poses[f"{b}.q"].astype(np.float32))
    # no grasp in 1 s: approach phase only, no force arrow; the desired frame comes from the log
    assert not fr["phase"].any() and not fr["force_world"].any()
    assert np.all(np.isfinite(fr["ee_position_des"])) and np.all(np.isfinite(fr["ee_quaternion_des"]))


def test_replay_html_embeds_every_body_and_frame(run_dir, written):
    replay = written[0]
    assert replay == run_dir / "replay.html" and replay.is_file()
    payload = read_replay_payload(replay)
    data = decode_payload(payload)
    poses, _ = read_log(run_dir / "bodies.parquet")
    F = len(poses["t"])
    assert payload["frames"] == F and data["t"].shape == (F,)
    np.testing.assert_allclose(data["t"], poses["t"], rtol=0, atol=1e-5)
    assert set(scene_bodies(run_dir)) <= set(data["bodies"])
    for i, b in enumerate(data["bodies"]):  # float32 of the logged poses, bit for bit
        np.testing.assert_array_equal(data["positions"][:, i], poses[f"{b}.p"].astype(np.float32))
        np.testing.assert_array_equal(data["quaternions"][:, i], poses[f"{b}.q"].astype(np.float32))
    # every body with visual geometry has mesh vertices (geometry is sent once, in body frames)
    mesh = load_scene_mesh(run_dir)
    assert mesh.bodies == data["bodies"][: len(mesh.bodies)]
    assert set(np.unique(mesh.vertex_body)) == set(range(len(mesh.bodies)))
    # the desired end-effector frame at frame 0 is the logged one
    log, _ = read_log(run_dir / "log.parquet")
    np.testing.assert_allclose(data["ee_position_des"][0], log["ee_position_des"][0], atol=1e-6)


def test_replay_is_self_contained_and_compact(written):
    text = written[0].read_text(encoding="utf-8")
    assert EXTERNAL.search(text) is None
    assert "<script src" not in text and "<link" not in text
    F = read_replay_payload(written[0])["frames"]
    # geometry once (< 150 kB) + about 0.6 kB per frame: the 2,600-frame SIM run stays below 2 MB
    assert len(text.encode()) < 150_000 + 650 * F


def test_arrow_scale_is_nice_and_bounded():
    assert arrow_scale(10.1, 0.02) == 0.05
    assert arrow_scale(0.0, 0.02) == 0.02
    assert arrow_scale(float("nan"), 0.02) == 0.02
    for peak in (0.3, 2.0, 10.0, 75.0):
        assert arrow_scale(peak, 0.02) * peak <= 0.6


# ---------------------------------------------------------------- snapshots


def test_snapshots_are_pngs_and_grasp_says_no_capture(run_dir, written):
    snaps = written[1]
    assert [p.name for p in snaps] == ["snapshot_start.png", "snapshot_grasp.png", "snapshot_end.png"]
    for p in snaps:
        w, h, text = png_info(p)
        assert 600 <= w <= 2000 and 400 <= h <= 1500
        assert 5_000 < p.stat().st_size < 2_000_000
    assert "no capture" in png_info(snaps[1])[2]["Description"]  # 1 s: no grasp
    for p in (snaps[0], snaps[2]):
        assert "placeholder" not in png_info(p)[2]["Description"]
        assert p.stat().st_size > 30_000  # a rendered scene, not a blank page


def test_grasp_snapshot_is_rendered_when_there_is_a_grasp(run_dir, tmp_path):
    """With a "grasp" instant, snapshot_grasp.png is a render; E is drawn at the site pose."""
    d = tmp_path / "run"
    shutil.copytree(run_dir, d)
    snaps = json.loads((d / "snapshots.json").read_text())
    snaps["grasp"] = snaps["end"]
    (d / "snapshots.json").write_text(json.dumps(snaps))
    out = write_snapshots(d)
    text = png_info(out[1])[2]
    assert "placeholder" not in text["Description"] and out[1].stat().st_size > 30_000
    # the end-effector site used for the close-up inset is on link7, at the tool tip
    mesh = load_scene_mesh(d)
    _, p = site_pose(mesh, poses_from_snapshot(snaps["grasp"]), "ee")
    _, p7 = poses_from_snapshot(snaps["grasp"])["link7"]
    assert np.linalg.norm(p - p7) == pytest.approx(0.2, abs=1e-6)


# ---------------------------------------------------------------- report


def test_report_has_metrics_table_and_links_every_file(run_dir, written):
    report = written[2]
    text = report.read_text(encoding="utf-8")
    assert EXTERNAL.search(text) is None
    assert 'id="metrics-table"' in text and "paper Table III" in text
    assert "1.90e-05" in text  # Table III SIM: max EE position error, approach
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["outcome"] in text
    for f in run_dir.iterdir():
        assert f'href="{f.name}"' in text, f.name
    # images inline, replay embedded
    assert text.count('src="data:image/png;base64,') == 5
    assert "srcdoc=" in text and 'href="replay.html"' in text
    assert "This run folder is incomplete" not in text


def test_report_survives_missing_files(run_dir, written, tmp_path):
    d = tmp_path / "partial"
    shutil.copytree(run_dir, d)
    for f in ("metrics.json", "fig5_tasks.png", "replay.html", "snapshot_grasp.png", "scenario.json"):
        (d / f).unlink()
    text = write_report(d).read_text(encoding="utf-8")
    assert "This run folder is incomplete" in text
    for f in ("metrics.json", "fig5_tasks.png", "replay.html", "snapshot_grasp.png", "scenario.json"):
        assert f in text
    assert 'href="log.parquet"' in text and "srcdoc=" not in text
    assert text.count('src="data:image/png;base64,') == 3  # fig6 + two snapshots


# ---------------------------------------------------------------- browser

CONSOLE_ERROR = re.compile(r"Uncaught|ERROR:CONSOLE|CONSOLE.*\b(?:\w*Error|error)\b")


def chromium(args: list[str], user_data: Path, timeout: float = 60.0) -> subprocess.CompletedProcess:
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={user_data}",
           "--enable-logging=stderr", "--v=0", "--window-size=1400,1000", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.mark.skipif(not CHROMIUM.exists(), reason="chromium is not installed (apt-get install chromium)")
@pytest.mark.parametrize("page", ["replay.html", "report.html"])
def test_pages_render_in_chromium_without_js_errors(run_dir, written, tmp_path, page):
    shot = tmp_path / f"{page}.png"
    url = (run_dir / page).resolve().as_uri()
    p = chromium([f"--screenshot={shot}", url], tmp_path / "profile")
    console = [ln for ln in p.stderr.splitlines() if "CONSOLE" in ln]
    errors = [ln for ln in console if CONSOLE_ERROR.search(ln)]
    assert not errors, "\n".join(errors)
    assert shot.is_file(), p.stderr[-2000:]
    w, h, _ = png_info(shot)
    assert (w, h) == (1400, 1000) and shot.stat().st_size > 20_000
    if page == "replay.html":  # the script ran through its first render
        dom = chromium(["--dump-dom", url], tmp_path / "profile2")
        assert 'data-ready="1"' in dom.stdout, dom.stderr[-2000:]
