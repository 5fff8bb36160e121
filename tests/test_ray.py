"""``evaluate --ray`` and ``reproduce --ray`` / ``--workers``: the episodes as Ray tasks (a local
instance on 127.0.0.1 with the dashboard off, or a two-node cluster on 127.0.0.1) or on a local
process pool give the serial run's results, in the same order (timings aside).

The Ray tests need the ``[distributed]`` extra (``pip install -e ".[distributed]"``) and are
skipped without it; every Ray instance they start is shut down by the test."""

from __future__ import annotations

import importlib.util
import json
import socket
import sys

import pytest

from blindgrasp_gym.cli import main
from blindgrasp_gym.evaluation import without_timings

needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                               reason='Ray is not installed: pip install -e ".[distributed]"')

MISSING = 'error: --ray needs Ray, which is not installed: pip install -e ".[distributed]"'
EVAL = ["evaluate", "--agent", "random,robust-pid", "--episodes", "4", "--seed", "3",
        "--env-kwargs", '{"horizon_s": 0.3, "randomize": true}', "--filter", "--no-progress"]
#: (study, its flags): multi-episode runs with filters and per-episode seeds; an ideal-contact
#: study with the physical mode beside it and the control runs of its claims
STUDY_FLAGS = ["--horizon-s", "0.3", "--max-episodes", "3", "--no-progress"]


def _load(path):
    return without_timings(json.loads(path.read_text()))


def _ray_is_down() -> bool:
    ray = sys.modules.get("ray")
    return ray is None or not ray.is_initialized()


@pytest.fixture(scope="module")
def serial_eval(tmp_path_factory):
    path = tmp_path_factory.mktemp("serial") / "serial.json"
    assert main(EVAL + ["--json", str(path)]) == 0
    data = _load(path)
    assert [e["seed"] for e in data["agents"]["random"]["episodes"]] == [3, 4, 5, 6]
    return data


@pytest.fixture(scope="module")
def serial_studies(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial-studies")
    for study in ("ch6-random", "ch4-gain-sweep"):
        assert main(["reproduce", study, "--out", str(out), *STUDY_FLAGS]) == 0
    return out


@needs_ray
def test_evaluate_on_a_local_ray_instance_equals_the_serial_run(serial_eval, tmp_path):
    assert main(EVAL + ["--ray", "--json", str(tmp_path / "ray.json")]) == 0
    assert _load(tmp_path / "ray.json") == serial_eval
    assert _ray_is_down()                  # the instance it started is shut down


@needs_ray
def test_evaluate_on_a_two_node_cluster_equals_the_serial_run(serial_eval, tmp_path):
    """Two Ray nodes (a head and a worker, one CPU each) on 127.0.0.1, made with Ray's own
    multi-node helper; ``--ray ADDRESS`` connects to the head."""
    from blindgrasp_gym.distributed import import_ray

    ray = import_ray("local")              # the nodes keep to the loopback interface
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True,
                      head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        assert cluster.address.startswith("127.0.0.1:")
        assert main(EVAL + ["--ray", cluster.address, "--workers", "2",
                            "--json", str(tmp_path / "cluster.json")]) == 0
        assert _load(tmp_path / "cluster.json") == serial_eval
        assert _ray_is_down()              # disconnected; the cluster still runs
        ray.init(address=cluster.address, logging_level="WARNING")
        assert len([n for n in ray.nodes() if n["Alive"]]) == 2
        ray.shutdown()
    finally:
        cluster.shutdown()


@needs_ray
def test_ray_address_nobody_answers_is_one_line(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]          # free: nothing listens there
    assert main(["evaluate", "--env-kwargs", '{"horizon_s": 0.1}', "--no-progress",
                 "--ray", f"127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: --ray 127.0.0.1:{port}: no Ray head")


@pytest.mark.parametrize("argv", [
    ["evaluate", "--ray", "--episodes", "1"],
    ["evaluate", "--ray", "127.0.0.1:6379"],
    ["reproduce", "ch5-slip", "--ray"],
    ["reproduce", "--ray", "ch5-slip"],
])
def test_without_ray_the_flag_says_what_to_install(argv, monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)        # `import ray` raises ImportError
    assert main(argv + ["--out", str(tmp_path)] * (argv[0] == "reproduce")) == 2
    assert capsys.readouterr().err.strip().splitlines() == [MISSING]
    assert not list(tmp_path.iterdir())                   # nothing ran


@pytest.mark.parametrize("study", ["ch6-random", "ch4-gain-sweep"])
def test_reproduce_workers_equal_the_serial_run(study, serial_studies, tmp_path):
    assert main(["reproduce", study, "--out", str(tmp_path), "--workers", "2",
                 *STUDY_FLAGS]) == 0
    assert _load(tmp_path / f"{study}.json") == _load(serial_studies / f"{study}.json")


@needs_ray
def test_reproduce_on_ray_equals_the_serial_run(serial_studies, tmp_path):
    # the study after --ray: argparse takes it for the address, the command gives it back
    assert main(["reproduce", "--ray", "ch6-random", "--out", str(tmp_path), *STUDY_FLAGS]) == 0
    assert _load(tmp_path / "ch6-random.json") == _load(serial_studies / "ch6-random.json")
    assert _ray_is_down()


@pytest.mark.parametrize("flags,match", [
    (["--workers", "0"], "--workers must be a positive integer, got '0'"),
    (["--workers", "two"], "--workers must be a positive integer, got 'two'"),
    (["--max-episodes", "0"], "--max-episodes must be > 0"),
    (["--horizon-s", "-1"], "--horizon-s must be > 0"),
])
def test_reproduce_bad_flags_are_one_line(flags, match, capsys, tmp_path):
    assert main(["reproduce", "ch5-slip", "--out", str(tmp_path / "out"), *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and match in err[0]
    assert not (tmp_path / "out").exists()                # refused before anything ran
