"""Build of the compiled core ``orbitgrasp._core`` (csrc/module.cpp and the headers it includes).

Everything else is in pyproject.toml. The core uses Pinocchio's and Eigen's headers only: they
come from the cmeel wheels named in ``[build-system] requires``. The compiled mission loop
(csrc/loop.hpp) also solves the two QPs in C: with daqp's own C sources, which are not in this
repository. They are taken from daqp's source distribution on PyPI (version and SHA-256 pinned
below), downloaded once into ``build/third_party/`` or read from the file named by the
environment variable ``ORBITGRASP_DAQP_SDIST`` (offline builds), and compiled with the flags of
daqp's own wheel.

If the compiler fails, the package installs without the core and the controller runs its numpy
reference path (``orbitgrasp.control.compiled.available()`` says which; the test suite fails in
that case, it does not skip). Without daqp's sources the core is built without the compiled loop
(``orbitgrasp._core.HAS_LOOP`` is False) and missions run the Python loop.
"""

import glob
import hashlib
import os
import site
import subprocess
import sys
import tarfile
import urllib.request

from pybind11.setup_helpers import Pybind11Extension, build_ext
from setuptools import setup

DAQP_VERSION = "0.11.0"
DAQP_URL = (
    "https://files.pythonhosted.org/packages/c2/5d/6ae925a74c02e68a1356a49261dc42af98fa1cda75c16428e49cb7b1f0f9/"
    f"daqp-{DAQP_VERSION}.tar.gz"
)
DAQP_SHA256 = "2f27baf18d2acca14186498e651b34e0bed455627e777d3fd8ba655e7e40f920"
# the flags of daqp's own setup.py (so that both QP paths run the same arithmetic)
DAQP_CFLAGS = ["-O3", "-DPROFILING", "-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math"]
HERE = os.path.dirname(os.path.abspath(__file__))


def cmeel_include_dirs() -> list[str]:
    roots = list(sys.path) + site.getsitepackages()
    found = []
    for root in roots:
        inc = os.path.join(root, "cmeel.prefix", "include")
        if os.path.isdir(inc) and inc not in found:
            found.append(inc)
    eigen = [d for inc in found for d in glob.glob(os.path.join(inc, "eigen3"))]
    return found + eigen


def daqp_sources() -> str | None:
    """The folder of daqp's C sources (``csrc``), fetched and checked if needed; None if they
    cannot be had (the core is then built without the compiled loop)."""
    root = os.path.join(HERE, "build", "third_party")
    src = os.path.join(root, f"daqp-{DAQP_VERSION}", "csrc")
    if os.path.isdir(os.path.join(src, "src")):
        return src
    archive = os.environ.get("ORBITGRASP_DAQP_SDIST") or os.path.join(root, f"daqp-{DAQP_VERSION}.tar.gz")
    try:
        os.makedirs(root, exist_ok=True)
        if not os.path.isfile(archive):
            print(f"orbitgrasp: downloading daqp {DAQP_VERSION}'s C sources from PyPI", file=sys.stderr)
            try:
                with urllib.request.urlopen(DAQP_URL, timeout=120) as r:
                    blob = r.read()
                with open(archive, "wb") as f:
                    f.write(blob)
            except OSError:  # e.g. only a package index of one's own: ask pip (it knows the index)
                subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "--no-binary", ":all:",
                                "-d", root, f"daqp=={DAQP_VERSION}"], check=True)
        with open(archive, "rb") as f:
            digest = hashlib.sha256(f.read()).hexdigest()
        if digest != DAQP_SHA256:
            raise ValueError(f"{archive}: SHA-256 {digest} is not daqp {DAQP_VERSION}'s {DAQP_SHA256}")
        with tarfile.open(archive) as tar:
            members = [m for m in tar.getmembers() if m.name.startswith(f"daqp-{DAQP_VERSION}/csrc/") and ".." not in m.name]
            tar.extractall(root, members=members)
        return src
    except Exception as exc:  # no network, no file: build the core without the compiled loop
        print(f"orbitgrasp: WARNING: daqp's C sources are not available ({exc}); "
              "the compiled mission loop is not built", file=sys.stderr)
        return None


daqp_src = daqp_sources()
libraries, macros, includes = [], [], cmeel_include_dirs()
if daqp_src is not None:
    libraries = [(
        "orbitgrasp_daqp",
        {"sources": sorted(glob.glob(os.path.join(daqp_src, "src", "*.c"))),
         "include_dirs": [os.path.join(daqp_src, "include")], "cflags": DAQP_CFLAGS},
    )]
    macros = [("ORBITGRASP_WITH_DAQP", None)]
    includes = [os.path.join(daqp_src, "include")] + includes

core = Pybind11Extension(
    "orbitgrasp._core",
    ["csrc/module.cpp"],
    include_dirs=includes,
    define_macros=[
        ("NDEBUG", None),
        ("BOOST_MPL_LIMIT_LIST_SIZE", "30"),
        ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
        ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None),
    ] + macros,
    extra_compile_args=["-O2", "-Wno-deprecated-declarations"],
    depends=glob.glob(os.path.join(HERE, "csrc", "*.hpp")),
    cxx_std=17,
)
core.optional = True


class BuildExt(build_ext):
    """build_ext that first builds daqp's static library (``build_ext --inplace`` alone does not)."""

    def run(self):
        if self.distribution.has_c_libraries():
            self.run_command("build_clib")
        super().run()


setup(ext_modules=[core], libraries=libraries, cmdclass={"build_ext": BuildExt})
