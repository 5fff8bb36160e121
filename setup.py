"""Build the optional compiled step kernel ``blindgrasp_gym._snapshot`` (everything else is in
pyproject.toml). It reads MuJoCo's mjData directly, so it compiles against the headers shipped in
the ``mujoco`` wheel; without a C compiler the install still succeeds and the environment uses
its pure-Python path (``BlindGraspEnv.unwrapped.snapshot_backend`` says which one runs)."""

import importlib.util
import os

from setuptools import Extension, setup


def _mujoco_include() -> list[str]:
    spec = importlib.util.find_spec("mujoco")
    if spec is None or not spec.submodule_search_locations:
        return []
    inc = os.path.join(spec.submodule_search_locations[0], "include")
    return [inc] if os.path.isdir(os.path.join(inc, "mujoco")) else []


include = _mujoco_include()
ext = [Extension("blindgrasp_gym._snapshot", ["blindgrasp_gym/_snapshot.c"],
                 include_dirs=include, extra_compile_args=["-O2", "-std=c11"],
                 optional=True)] if include else []
setup(ext_modules=ext)
