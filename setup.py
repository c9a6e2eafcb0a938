"""Build of the compiled controller core ``orbitgrasp._core`` (csrc/core.cpp).

Everything else is in pyproject.toml. The core uses Pinocchio's and Eigen's headers only (no
library is linked besides Python): they come from the cmeel wheels named in
``[build-system] requires``. If the compiler fails, the package installs without the core and
the controller runs its numpy reference path (``orbitgrasp.control.compiled.available()``
says which; the test suite fails in that case, it does not skip).
"""

import glob
import os
import site
import sys

from pybind11.setup_helpers import Pybind11Extension, build_ext
from setuptools import setup


def cmeel_include_dirs() -> list[str]:
    roots = list(sys.path) + site.getsitepackages()
    found = []
    for root in roots:
        inc = os.path.join(root, "cmeel.prefix", "include")
        if os.path.isdir(inc) and inc not in found:
            found.append(inc)
    eigen = [d for inc in found for d in glob.glob(os.path.join(inc, "eigen3"))]
    return found + eigen


core = Pybind11Extension(
    "orbitgrasp._core",
    ["csrc/core.cpp"],
    include_dirs=cmeel_include_dirs(),
    define_macros=[
        ("NDEBUG", None),
        ("BOOST_MPL_LIMIT_LIST_SIZE", "30"),
        ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
        ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None),
    ],
    extra_compile_args=["-O2", "-Wno-deprecated-declarations"],
    cxx_std=17,
)
core.optional = True

setup(ext_modules=[core], cmdclass={"build_ext": build_ext})
