"""The install (issue 13): the wheel carries a compiled core that loads on a machine without a
compiler, and a run without the core says so.

The wheel test builds ``pip wheel .`` from this tree (the build cache of setup.py under
build/core-cache makes that a copy when the core was built before with the same sources and
flags; the build requirements come with the ``test`` extra), installs it with ``--no-deps`` into a
fresh venv that sees the installed dependencies (``--system-site-packages``, and the running
venv's site-packages as a plain path) but not this source tree, hides every compiler (PATH without gcc/g++,
CC/CXX=false), and flies a short mission from there.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from orbitgrasp.cli import main
from orbitgrasp.control import compiled

ROOT = Path(__file__).resolve().parents[1]


def _no_compiler_env(bindir: Path, tmp: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env.update(PATH=str(bindir), CC="false", CXX="false", HOME=str(tmp), MPLBACKEND="Agg")
    return env


@pytest.mark.slow
def test_wheel_installs_and_runs_its_core_without_a_compiler(tmp_path):
    if not compiled.available():
        pytest.fail(f"the compiled core is not available here ({compiled.UNAVAILABLE_REASON}): nothing to package")
    dist = tmp_path / "dist"
    # the wheel, from this tree, with this environment's build requirements (no download)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist),
                    str(ROOT)], check=True, cwd=tmp_path)
    wheels = list(dist.glob("orbitgrasp-*.whl"))
    assert len(wheels) == 1, wheels
    # a fresh venv over the installed dependencies (the base interpreter's site-packages)
    env_dir = tmp_path / "venv"
    base = Path(getattr(sys, "_base_executable", sys.executable)).resolve()
    subprocess.run([str(base), "-m", "venv", "--system-site-packages", str(env_dir)], check=True)
    py = env_dir / "bin" / "python"
    if sys.prefix != sys.base_prefix:  # run from a venv: its site-packages hold the dependencies; a
        # plain path entry (its .pth files, the editable install of this tree among them, are not read)
        purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                 check=True, capture_output=True, text=True).stdout.strip()
        deps = sorted({str(Path(p)) for p in __import__("site").getsitepackages()})
        # and the lines of their own .pth files but this tree's editable install (e.g. the pin
        # wheel's `import cmeel_pth`, which puts Pinocchio's prefix on the path)
        hooks = [line for d in deps for f in sorted(Path(d).glob("*.pth")) if "orbitgrasp" not in f.name
                 for line in f.read_text().splitlines() if line.strip() and not line.startswith("#")]
        (Path(purelib) / "orbitgrasp_test_deps.pth").write_text("\n".join(deps + hooks) + "\n")
    subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheels[0])], check=True)
    # no compiler anywhere on the PATH: only the venv's scripts
    bindir = tmp_path / "bin"
    bindir.mkdir()
    for tool in ("gcc", "g++", "cc", "c++"):
        assert not (env_dir / "bin" / tool).exists()
    env = _no_compiler_env(env_dir / "bin", tmp_path)
    work = tmp_path / "elsewhere"
    work.mkdir()
    probe = (
        "import json, orbitgrasp, orbitgrasp._core as c\n"
        "from orbitgrasp.control import compiled\n"
        "print(json.dumps({'pkg': orbitgrasp.__file__, 'core': c.__file__, 'loop': bool(c.HAS_LOOP),"
        " 'available': compiled.available()}))\n"
    )
    res = subprocess.run([str(py), "-c", probe], env=env, cwd=work, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout.strip().splitlines()[-1])
    site = str(env_dir.resolve())
    assert str(Path(info["pkg"]).resolve()).startswith(site), info  # the installed copy, not src/
    assert str(Path(info["core"]).resolve()).startswith(site), info
    assert info["loop"] and info["available"]
    # a short mission on the installed core and its compiled loop
    out = work / "run"
    res = subprocess.run([str(env_dir / "bin" / "orbitgrasp"), "run", "sim", "--duration", "0.3", "--out", str(out),
                          "--no-figures", "--no-replay", "--no-progress"], env=env, cwd=work, capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stderr
    assert "core: compiled" in res.stdout and "loop: compiled" in res.stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["controller_core"] == "compiled" and m["mission_loop"] == "compiled" and m["compiled_loop_steps"] > 0
    assert shutil.which("g++", path=env["PATH"]) is None


def test_a_run_without_the_core_says_so(tmp_path, capsys, monkeypatch):
    # as installed with ORBITGRASP_NO_CORE=1 (or a core that does not load)
    monkeypatch.setattr(compiled, "_core", None)
    monkeypatch.setattr(compiled, "UNAVAILABLE_REASON", "not installed")
    out = tmp_path / "run"
    assert main(["run", "sim", "--duration", "0.05", "--out", str(out), "--no-figures", "--no-replay",
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    line = next(x for x in printed.splitlines() if x.startswith("core: "))
    assert line.startswith("core: reference") and "loop: python" in line
    m = json.loads((out / "metrics.json").read_text())
    assert m["controller_core"] == "reference" and m["mission_loop"] == "python" and m["compiled_loop_steps"] == 0


def test_a_run_with_the_core_says_so(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "sim", "--duration", "0.05", "--out", str(out), "--no-figures", "--no-replay",
                 "--no-progress"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("core: "))
    m = json.loads((out / "metrics.json").read_text())
    assert line.startswith(f"core: {m['controller_core']}") and f"loop: {m['mission_loop']}" in line
    assert m["controller_core"] == ("compiled" if compiled.available() else "reference")
