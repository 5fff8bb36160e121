"""The package's layers import downwards only: a lower package never imports a higher one
(not even lazily inside a function), so the hardware side builds on the shared core, not on the
simulated env's internals."""

import ast
import pathlib

import pytest

import blindgrasp_gym

ROOT = pathlib.Path(blindgrasp_gym.__file__).parent
HIGHER = ("envs", "wrappers", "agents", "training", "experiments", "cli", "evaluation",
          "executed_actions")
#: package → the packages it must not import
FORBIDDEN = {
    "grasp": ("core", "sensing", "hardware", *HIGHER),
    "models": ("core", "sensing", "hardware", *HIGHER),
    "sensing": ("core", "hardware", *HIGHER),
    "core": ("hardware", *HIGHER),
    "hardware": HIGHER,
}


def _imports(path: pathlib.Path, package: str) -> set[str]:
    """The first-level subpackages of blindgrasp_gym that ``path`` imports."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module and node.module.startswith("blindgrasp_gym."):
                out.add(node.module.split(".")[1])
            elif node.level == 1:            # from .x import y inside the package itself
                out.add(package)
            elif node.level == 2:            # from ..x import y
                if node.module:
                    out.add(node.module.split(".")[0])
                else:
                    out.update(a.name for a in node.names)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("blindgrasp_gym."):
                    out.add(a.name.split(".")[1])
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_upward_imports(package):
    bad = {}
    for path in sorted((ROOT / package).glob("*.py")):
        up = _imports(path, package) & set(FORBIDDEN[package])
        if up:
            bad[path.name] = sorted(up)
    assert not bad, f"{package} imports upwards: {bad}"


def test_the_checker_sees_an_upward_import(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("def f():\n    from ..envs.blind_grasp import BlindGraspEnv\n")
    assert "envs" in _imports(p, "hardware")
