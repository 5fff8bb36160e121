"""Build the five optional C extensions (everything else is in pyproject.toml):

* ``blindgrasp_gym._snapshot``, the env's per-step readout. It takes the MuJoCo bindings' arrays
  (no MuJoCo headers, no version coupling) and builds NumPy arrays, so it compiles against
  NumPy's headers.
* ``blindgrasp_gym._cbf_rows``, the safety filter's constraint rows (pure math on arrays). With
  NumPy's headers it reads NumPy arrays through NumPy's C API (``CBF_NUMPY``), without them
  through the buffer protocol (the same results, slower calls).
* ``blindgrasp_gym._gi_qp``, the dual active-set QP solver of ``gi_qp`` (the filter's ``"gi"``
  backend), on plain arrays, read the same two ways (``GI_NUMPY``).
* ``blindgrasp_gym._tree_dynamics``, the filter's nominal hand terms (kinematics, Jacobians and
  their rates, M⁻¹, the bias force) on the model's constants, the twin of its MuJoCo calls
  (``models.tree_dynamics``); with NumPy's headers only.
* ``blindgrasp_gym._robust_pid``, the robust PID law of thesis §4.3 on the nominal's fingertip
  terms (``agents.robust_pid``, ``act_from_terms``: the safety filter's backup); with NumPy's
  headers only.

Without a C compiler the install still succeeds and each falls back to its Python reference
paths (``env.unwrapped.snapshot_backend`` and ``GraspConstraintFilter.backend`` say which runs)."""

from setuptools import Extension, setup


def _numpy_include() -> list[str]:
    try:
        import numpy
    except ImportError:
        return []
    return [numpy.get_include()]


np_include = _numpy_include()
flags = ["-O2", "-std=c11"]
# -O3 lets GCC vectorise the rows' products across independent entries; ISO C (no FMA
# contraction, no -ffast-math) keeps every entry's additions in source order, so the same bits
# (the AVX2 clones' attribute, shared by the rows kernel and the QP solver)
clones = ["blindgrasp_gym/_wide_clones.h", "blindgrasp_gym/_gi_core.h", "blindgrasp_gym/_vec3.h"]
ext = [Extension("blindgrasp_gym._cbf_rows", ["blindgrasp_gym/_cbf_rows.c"], depends=clones,
                 include_dirs=np_include,
                 define_macros=[("CBF_NUMPY", "1")] if np_include else [],
                 extra_compile_args=["-O3", "-std=c11"], optional=True)]
ext.append(Extension("blindgrasp_gym._gi_qp", ["blindgrasp_gym/_gi_qp.c"], depends=clones,
                     include_dirs=np_include,
                     define_macros=[("GI_NUMPY", "1")] if np_include else [],
                     extra_compile_args=["-O3", "-std=c11"], optional=True))
if np_include:
    ext.append(Extension("blindgrasp_gym._snapshot", ["blindgrasp_gym/_snapshot.c"],
                         include_dirs=np_include, extra_compile_args=flags,
                         optional=True))
    shared = ["blindgrasp_gym/_np_doubles.h", "blindgrasp_gym/_vec3.h"]   # argument check, 3-vectors
    ext.append(Extension("blindgrasp_gym._tree_dynamics", ["blindgrasp_gym/_tree_dynamics.c"],
                         depends=shared, include_dirs=np_include,
                         extra_compile_args=["-O2", "-std=c11"], optional=True))
    ext.append(Extension("blindgrasp_gym._robust_pid", ["blindgrasp_gym/_robust_pid.c"],
                         depends=shared, include_dirs=np_include,
                         extra_compile_args=["-O2", "-std=c11"], optional=True))
setup(ext_modules=ext)
