"""Build the two optional C extensions (everything else is in pyproject.toml):

* ``blindgrasp_gym._snapshot``, the env's per-step readout. It reads MuJoCo's mjData directly, so
  it compiles against the headers shipped in the ``mujoco`` wheel (and NumPy's, for the arrays
  it returns).
* ``blindgrasp_gym._cbf_rows``, the safety filter's constraint rows (pure math on arrays).

Without a C compiler the install still succeeds and both fall back to their Python reference
paths (``env.unwrapped.snapshot_backend`` and ``GraspConstraintFilter.backend`` say which runs)."""

import importlib.util
import os

from setuptools import Extension, setup


def _mujoco_include() -> list[str]:
    spec = importlib.util.find_spec("mujoco")
    if spec is None or not spec.submodule_search_locations:
        return []
    inc = os.path.join(spec.submodule_search_locations[0], "include")
    return [inc] if os.path.isdir(os.path.join(inc, "mujoco")) else []


def _numpy_include() -> list[str]:
    try:
        import numpy
    except ImportError:
        return []
    return [numpy.get_include()]


include = _mujoco_include()
np_include = _numpy_include()
flags = ["-O2", "-std=c11"]
ext = [Extension("blindgrasp_gym._cbf_rows", ["blindgrasp_gym/_cbf_rows.c"],
                 extra_compile_args=flags, optional=True)]
if include and np_include:
    ext.append(Extension("blindgrasp_gym._snapshot", ["blindgrasp_gym/_snapshot.c"],
                         include_dirs=include + np_include, extra_compile_args=flags,
                         optional=True))
setup(ext_modules=ext)
