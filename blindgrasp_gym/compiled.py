"""The package's optional C extensions: whether one may be used, and why not.

Five hot paths have a compiled kernel beside their reference implementation:
``blindgrasp_gym._snapshot`` (the env's per-step readout, :mod:`.sensing.snapshot`),
``blindgrasp_gym._cbf_rows`` (the safety filter's constraint rows and the robust configuration's
per-step terms, :mod:`.wrappers.cbf_rows`), ``blindgrasp_gym._gi_qp`` (the ``"gi"`` QP
backend's dual active-set solver, :mod:`.gi_qp`) and ``blindgrasp_gym._tree_dynamics`` (the
filter's nominal hand terms, whose reference is MuJoCo's own calls,
:mod:`.models.tree_dynamics`) and ``blindgrasp_gym._robust_pid`` (the robust PID law on given
fingertip terms, the filter's backup, :mod:`.agents.robust_pid`).
``pip install`` builds them when a C compiler is there (setup.py); otherwise, or with the
environment variable ``BLINDGRASP_PURE_PYTHON=1``, the Python paths run. The tests compare the
two paths.
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

__all__ = ["PURE_PYTHON_VARIABLE", "import_extension"]

PURE_PYTHON_VARIABLE = "BLINDGRASP_PURE_PYTHON"


def import_extension(name: str) -> tuple[ModuleType | None, str]:
    """(``blindgrasp_gym.<name>`` or None, why not): None when ``BLINDGRASP_PURE_PYTHON`` is
    set (to anything but 0) or the extension was not built."""
    if os.environ.get(PURE_PYTHON_VARIABLE, "") not in ("", "0"):
        return None, f"{PURE_PYTHON_VARIABLE} is set"
    try:
        return importlib.import_module(f"blindgrasp_gym.{name}"), ""
    except ImportError:
        return None, (f"blindgrasp_gym.{name} is not built (it needs a C compiler at install "
                      "time: pip install -e . rebuilds it)")
