"""Build of the compiled core ``orbitgrasp._core`` (csrc/: its translation units and headers).

Everything else is in pyproject.toml. What is compiled, and how:

* Translation units that compile in parallel (one job per core, ``ORBITGRASP_BUILD_JOBS``
  overrides), longest first: csrc/core.cpp (the controller's equations, Eigen), csrc/loop.cpp
  (the compiled mission loop and daqp's C interface), csrc/module.cpp (the bindings),
  csrc/terms.cpp (the only unit that includes Pinocchio: its algorithm headers with
  ``PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION``, so that the algorithms are linked from the
  ``libpinocchio`` wheel's ``libpinocchio_default`` instead of being compiled here), and daqp's C
  sources (the flags of daqp's own wheel, so that both QP paths run the same arithmetic). The
  headers come from the wheels of ``[build-system] requires``; the extension finds
  libpinocchio_default at run time through ``import pinocchio`` (orbitgrasp.control.compiled
  imports it first) or its run path.
* daqp's C sources are not in this repository: setup.py asks pip for daqp's source distribution
  (``pip download`` of the pinned version, from whatever index pip is configured with), checks its
  SHA-256 and keeps it in ``build/third_party/``. Offline: set ``ORBITGRASP_DAQP_SDIST`` to the
  path of daqp-0.11.0.tar.gz (the same SHA-256 is checked).
* A finished extension is kept in ``build/core-cache/<key>/``, the key a hash of the sources,
  daqp's archive, the flags, the compiler's version, the Python ABI and the versions of pybind11,
  Eigen and Pinocchio: a re-install with nothing changed copies it instead of compiling
  (also under pip's build isolation and for editable installs, which build in this tree).
* No quiet failure: if the core cannot be built (no C++ compiler, compile error, no daqp
  sources) the install fails with a message saying what is missing. ``ORBITGRASP_NO_CORE=1``
  installs without the core: the controller then runs its numpy reference path (same results,
  several times slower) and ``orbitgrasp run`` says so in its summary.
"""

import glob
import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import tempfile
import textwrap
from concurrent.futures import ThreadPoolExecutor

from setuptools import setup

DAQP_VERSION = "0.11.0"
DAQP_SHA256 = "2f27baf18d2acca14186498e651b34e0bed455627e777d3fd8ba655e7e40f920"
# the flags of daqp's own setup.py (so that both QP paths run the same arithmetic)
DAQP_CFLAGS = ["-O3", "-DPROFILING", "-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math"]
CXX_FLAGS = ["-O2", "-Wno-deprecated-declarations"]
# Pinocchio's compile definitions (those its CMake config gives its users of pinocchio_default)
MACROS = [
    ("NDEBUG", None),
    ("BOOST_MPL_LIMIT_LIST_SIZE", "30"),
    ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
    ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None),
    ("BOOST_FUSION_INVOKE_MAX_ARITY", "12"),
    ("PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION", None),
    ("ORBITGRASP_WITH_DAQP", None),
]
# the C++ units, longest compile first (measured; see README "Performance")
UNITS = ["csrc/core.cpp", "csrc/loop.cpp", "csrc/module.cpp", "csrc/terms.cpp"]
HERE = os.path.dirname(os.path.abspath(__file__))
NO_CORE = os.environ.get("ORBITGRASP_NO_CORE", "").strip() not in ("", "0")


class CoreBuildError(SystemExit):
    """The core cannot be built: one paragraph for the user (pip prints it), then exit 1."""

    def __init__(self, what: str):
        text = textwrap.fill(
            f"orbitgrasp: cannot build the compiled core (orbitgrasp._core): {what} "
            "To install without the core, set ORBITGRASP_NO_CORE=1 (for example "
            "'ORBITGRASP_NO_CORE=1 python3 -m pip install -e .'): the controller then runs its numpy "
            "reference path, with the same results but several times slower, and 'orbitgrasp run' "
            "says 'core: reference' in its summary.", 96)
        super().__init__("\n" + text + "\n")


def _log(msg: str) -> None:
    print(f"orbitgrasp: {msg}", file=sys.stderr, flush=True)


def cmeel_prefixes() -> list[str]:
    """The cmeel.prefix folders on sys.path (the build requirements' Eigen and Pinocchio)."""
    import site

    found = []
    for root in list(sys.path) + site.getsitepackages():
        pre = os.path.join(root, "cmeel.prefix")
        if os.path.isdir(os.path.join(pre, "include")) and pre not in found:
            found.append(pre)
    return found


def _pip_env() -> dict:
    """The environment for a pip child process: without the build isolation's path changes (the
    child is the installing environment's own pip, with the user's pip configuration)."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONNOUSERSITE", "PYTHONHOME")}


def daqp_sources() -> tuple[str, str]:
    """(folder of daqp's C sources, SHA-256 of the archive), from the archive named by
    ORBITGRASP_DAQP_SDIST or one pip downloads once into build/third_party/."""
    root = os.path.join(HERE, "build", "third_party")
    os.makedirs(root, exist_ok=True)
    archive = os.environ.get("ORBITGRASP_DAQP_SDIST") or os.path.join(root, f"daqp-{DAQP_VERSION}.tar.gz")
    if not os.path.isfile(archive):
        if os.environ.get("ORBITGRASP_DAQP_SDIST"):
            raise CoreBuildError(f"ORBITGRASP_DAQP_SDIST={archive} is not a file.")
        _log(f"asking pip for daqp {DAQP_VERSION}'s source distribution (its C sources)")
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--no-binary", "daqp", "--disable-pip-version-check",
               "-q", "-d", root, f"daqp=={DAQP_VERSION}"]
        res = subprocess.run(cmd, env=_pip_env(), capture_output=True, text=True)
        if res.returncode != 0 or not os.path.isfile(archive):
            tail = " ".join((res.stderr or res.stdout).strip().splitlines()[-2:])
            raise CoreBuildError(
                f"daqp {DAQP_VERSION}'s C sources could not be had from pip ({tail}). Offline, download "
                f"daqp-{DAQP_VERSION}.tar.gz elsewhere ('pip download --no-deps --no-binary daqp daqp=={DAQP_VERSION}') "
                "and set ORBITGRASP_DAQP_SDIST to its path.")
    with open(archive, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    if digest != DAQP_SHA256:
        raise CoreBuildError(f"{archive} has SHA-256 {digest}, not daqp {DAQP_VERSION}'s {DAQP_SHA256}.")
    src = os.path.join(root, f"daqp-{DAQP_VERSION}-{digest[:12]}")
    if not os.path.isdir(os.path.join(src, "csrc", "src")):
        tmp = tempfile.mkdtemp(dir=root)
        with tarfile.open(archive) as tar:
            prefix = f"daqp-{DAQP_VERSION}/csrc/"
            members = [m for m in tar.getmembers() if m.name.startswith(prefix) and ".." not in m.name
                       and (m.isfile() or m.isdir())]
            tar.extractall(tmp, members=members)
        shutil.rmtree(src, ignore_errors=True)
        os.replace(os.path.join(tmp, f"daqp-{DAQP_VERSION}"), src)
        shutil.rmtree(tmp, ignore_errors=True)
    return os.path.join(src, "csrc"), digest


def runtime_dirs() -> list[str]:
    """Where libpinocchio_default is at run time (the ``pin`` dependency's libpinocchio): next to
    an installed package (``$ORIGIN/../cmeel.prefix/lib``) and in the installing environment's
    site-packages, not in the temporary build environment. (``import pinocchio``, which
    orbitgrasp.control.compiled does before importing the core, loads it in any case.)"""
    import site

    roots = [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]] + site.getsitepackages()
    dirs = ["$ORIGIN/../cmeel.prefix/lib"]
    for r in roots:
        d = os.path.join(r, "cmeel.prefix", "lib")
        if d not in dirs and "pip-build-env" not in d:
            dirs.append(d)
    return dirs


def _version(dist: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return "?"


if NO_CORE:
    _log("ORBITGRASP_NO_CORE is set: installing without the compiled core (numpy reference path)")
    ext_modules, cmdclass = [], {}
else:
    from pybind11.setup_helpers import Pybind11Extension, build_ext

    class BuildCore(build_ext):
        """build_ext for orbitgrasp._core: checks the compiler, compiles the units in parallel with
        their own flags, links libpinocchio_default, and keeps/reuses the result in build/core-cache."""

        def build_extension(self, ext):
            out = self.get_ext_fullpath(ext.name)
            prefixes = cmeel_prefixes()
            libdirs = [os.path.join(p, "lib") for p in prefixes
                       if glob.glob(os.path.join(p, "lib", "libpinocchio_default.so*"))]
            if not prefixes or not libdirs:
                raise CoreBuildError("the build requirements' Eigen/Pinocchio headers or libpinocchio_default "
                                     "were not found (cmeel.prefix on sys.path); build with pip, which installs them.")
            self._check_compiler()
            daqp_dir, daqp_sha = daqp_sources()
            includes = [os.path.join(daqp_dir, "include")] + [os.path.join(p, "include") for p in prefixes] + \
                [os.path.join(p, "include", "eigen3") for p in prefixes] + list(ext.include_dirs)
            c_sources = sorted(glob.glob(os.path.join(daqp_dir, "src", "*.c")))
            key = self._key(ext, daqp_sha)
            cached = os.path.join(HERE, "build", "core-cache", key, os.path.basename(out))
            os.makedirs(os.path.dirname(out), exist_ok=True)
            if os.path.isfile(cached) and not self.force:
                _log(f"compiled core unchanged (build/core-cache/{key}): not compiling again")
                shutil.copyfile(cached, out)
                return
            objdir = os.path.join(self.build_temp, "core-" + key)
            cc = self.compiler
            cxx_args = list(ext.extra_compile_args)
            jobs = [(os.path.join(HERE, u), MACROS, cxx_args) for u in UNITS] + \
                   [(c, [], DAQP_CFLAGS) for c in c_sources]
            n = int(os.environ.get("ORBITGRASP_BUILD_JOBS") or os.cpu_count() or 1)
            _log(f"compiling the core: {len(UNITS)} C++ units and daqp's {len(c_sources)} C files, {n} at a time "
                 "(about 1 minute on 2 cores)")

            def compile_one(job):
                src, macros, args = job
                return cc.compile([src], output_dir=objdir, macros=macros, include_dirs=includes,
                                  extra_postargs=args, depends=ext.depends)[0]

            try:
                with ThreadPoolExecutor(max_workers=max(n, 1)) as pool:
                    objects = list(pool.map(compile_one, jobs))
                lib = libdirs[0]
                cc.link_shared_object(
                    objects, out, libraries=["pinocchio_default"], library_dirs=[lib],
                    extra_postargs=list(ext.extra_link_args) + [f"-Wl,-rpath-link,{lib}"] +
                    [f"-Wl,-rpath,{d}" for d in runtime_dirs()],
                    target_lang="c++")
            except Exception as exc:  # (CompileError, LinkError, OSError: a CoreBuildError passes through)
                raise CoreBuildError(f"the compiler failed ({str(exc).strip()[-300:]}); its output is above.") from exc
            os.makedirs(os.path.dirname(cached), exist_ok=True)
            shutil.copyfile(out, cached + ".tmp")
            os.replace(cached + ".tmp", cached)

        def _check_compiler(self):
            """A C and a C++ compiler that work (a one-line program each): else the message."""
            cc = self.compiler
            tmp = tempfile.mkdtemp()
            try:
                for name, text in (("probe.c", "int probe(void) { return 0; }\n"),
                                   ("probe.cpp", "#include <vector>\nint probe() { return std::vector<int>(1)[0]; }\n")):
                    path = os.path.join(tmp, name)
                    with open(path, "w") as f:
                        f.write(text)
                    try:
                        cc.compile([path], output_dir=tmp, extra_postargs=["-std=c++17"] if name.endswith("cpp") else [])
                    except Exception as exc:
                        what = "C++ compiler (g++)" if name.endswith("cpp") else "C compiler (gcc)"
                        raise CoreBuildError(
                            f"no working {what} was found (it failed on a one-line program: "
                            f"{str(exc).strip()[-200:]}). Install one (Debian/Ubuntu: 'apt-get install g++'; "
                            "it brings gcc too) and install again.") from exc
            finally:
                shutil.rmtree(tmp, ignore_errors=True)

        def _key(self, ext, daqp_sha: str) -> str:
            h = hashlib.sha256()
            for path in sorted(glob.glob(os.path.join(HERE, "csrc", "*"))) + [os.path.abspath(__file__)]:
                with open(path, "rb") as f:
                    h.update(os.path.basename(path).encode() + b"\0" + f.read())
            try:
                cver = subprocess.run(self.compiler.compiler_so[:1] + ["--version"], capture_output=True,
                                      text=True).stdout
            except OSError:
                cver = "?"
            parts = [daqp_sha, repr(MACROS), repr(list(ext.extra_compile_args)), repr(DAQP_CFLAGS),
                     repr(self.compiler.compiler_so), repr(self.compiler.linker_so), cver,
                     sysconfig.get_config_var("EXT_SUFFIX") or "", sys.version,
                     _version("pybind11"), _version("cmeel-eigen"), _version("libpinocchio")]
            h.update("\0".join(parts).encode())
            return h.hexdigest()[:16]

    core = Pybind11Extension(
        "orbitgrasp._core",
        UNITS,
        extra_compile_args=CXX_FLAGS,
        depends=sorted(glob.glob(os.path.join("csrc", "*.hpp"))),
        cxx_std=17,
    )
    ext_modules, cmdclass = [core], {"build_ext": BuildCore}

setup(ext_modules=ext_modules, cmdclass=cmdclass)
