"""The command line: a short run writes a complete run folder; bad input exits 2, no traceback."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from orbitgrasp.analysis.logio import read_log
from orbitgrasp.cli import main


def test_run_writes_a_complete_folder_and_report_rereads_it(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run", "sim", "--out", str(out), "--duration", "0.5", "--no-progress"])
    assert rc == 0
    assert (out / "STATUS").read_text().strip() == "complete"
    page = (out / "report.html").read_text()
    assert "incomplete" not in page and 'id="missing-files"' not in page  # written after STATUS
    for f in ("log.parquet", "metrics.json", "scenario.toml", "scenario.json", "fig5_tasks.png", "fig6_momentum.png"):
        assert (out / f).is_file(), f
    m = json.loads((out / "metrics.json").read_text())
    assert m["outcome"] == "ended before capture" and m["captured"] is False
    log, meta = read_log(out / "log.parquet")
    assert meta["scenario"] == "sim" and log["q"].shape[1] == 7
    assert np.all(np.diff(log["t"]) > 0)
    printed = capsys.readouterr().out
    assert "max EE position error, approach" in printed and "1.90e-05" in printed
    # an existing run folder is not overwritten without --force
    assert main(["run", "sim", "--out", str(out), "--duration", "0.1", "--no-progress"]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["report", str(out), "--no-figures"]) == 0
    assert "outcome: ended before capture" in capsys.readouterr().out


def test_bad_scenario_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[client]\nmass_kg = -1\n")
    p = subprocess.run([sys.executable, "-m", "orbitgrasp.cli", "run", str(bad), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert str(bad) in p.stderr and "client.mass_kg" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
