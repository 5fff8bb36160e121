# Rendering tests need an offscreen OpenGL backend on a machine without a display; MuJoCo reads
# MUJOCO_GL when it is first imported, so choose it before anything imports mujoco.
from blindgrasp_gym.rendering import choose_offscreen_backend

choose_offscreen_backend()

import os  # noqa: E402

# Every Ray node a test starts keeps to 127.0.0.1, whichever test imports Ray first (Ray reads
# this once, at its import; blindgrasp_gym.distributed sets it for loopback addresses too).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from blindgrasp_gym.compiled import PURE_PYTHON_VARIABLE  # noqa: E402
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv  # noqa: E402

HANDS = ["HandModel1", "Allegro10x", "Allegro"]
#: ``BLINDGRASP_REQUIRE_COMPILED=1``: fail at once when a compiled kernel does not load (the CI
#: pass on the lowest allowed MuJoCo must run the compiled path, not fall back silently).
REQUIRE_COMPILED = "BLINDGRASP_REQUIRE_COMPILED"


def _pure_python() -> bool:
    return os.environ.get(PURE_PYTHON_VARIABLE, "") not in ("", "0")


def pytest_configure(config):
    config.addinivalue_line("markers", "compiled: needs the compiled kernels (skipped when "
                                       f"{PURE_PYTHON_VARIABLE} is set)")


def pytest_sessionstart(session):
    if os.environ.get(REQUIRE_COMPILED, "") not in ("", "0"):
        from blindgrasp_gym.compiled import import_extension
        from blindgrasp_gym.sensing.snapshot import load_kernel
        from blindgrasp_gym.wrappers.cbf_rows import load_rows_kernel

        for name, (kernel, why) in (("_snapshot", load_kernel()), ("_cbf_rows", load_rows_kernel()),
                                    ("_gi_qp", import_extension("_gi_qp")),
                                    ("_tree_dynamics", import_extension("_tree_dynamics")),
                                    ("_robust_pid", import_extension("_robust_pid"))):
            if kernel is None:
                raise pytest.UsageError(f"{REQUIRE_COMPILED} is set but {name} does not load: {why}")


def pytest_collection_modifyitems(config, items):
    if not _pure_python():
        return
    skip = pytest.mark.skip(reason=f"{PURE_PYTHON_VARIABLE} is set: the compiled kernels are off")
    for item in items:
        if "compiled" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="module")
def hm1():
    env = BlindGraspEnv(hand="HandModel1")
    env.reset(seed=0)
    yield env
    env.close()


def hold(env, info):
    return np.asarray(info["hold_torque"], dtype=np.float32)


@pytest.fixture
def relaxed_qps():
    """A function: the relaxed QPs (A, b, u_nom, x_l, x_u) that a ``GraspSafetyFilter`` ``f``
    solves over ±u_max random torques on each of ``seeds`` (up to ``steps`` steps each), the
    filter's own solves left as they are."""
    from blindgrasp_gym.agents import make_agent

    def capture(f, seeds, steps=300):
        flt = f.filter
        caps = []
        real = flt._solve_relaxed

        def spy(A, b, u_nom, xl, xu):
            caps.append((A.copy(), b.copy(), u_nom.copy(), xl.copy(), xu.copy()))
            return real(A, b, u_nom, xl, xu)
        flt._solve_relaxed = spy
        policy = make_agent("random", f)
        try:
            for seed in seeds:
                obs, _ = f.reset(seed=seed)
                policy.reset()
                for _ in range(steps):
                    obs, _, term, trunc, _ = f.step(policy.act(obs))
                    if term or trunc:
                        break
        finally:
            del flt._solve_relaxed              # the method again
        return caps
    return capture
