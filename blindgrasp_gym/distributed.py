"""Episodes over a Ray cluster (``evaluate --ray``, ``reproduce --ray``): the items of
:func:`blindgrasp_gym.parallel.map_in_order` as Ray tasks, the results in the order of the items,
so a cluster's run equals the serial one (timings aside).

Ray is the optional ``[distributed]`` extra (``pip install -e ".[distributed]"``); nothing here
imports it before it is needed. An address is ``"local"`` (start a Ray instance on 127.0.0.1 for
this command, dashboard off, stopped at its end), ``auto`` (the cluster this machine's ``ray
start`` joined) or the ``HOST:PORT`` of a head node (``ray start --head``); see docs/scaling.md.
"""

from __future__ import annotations

import contextlib
import functools
import ipaddress
import os
import socket
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import Any

__all__ = ["INSTALL", "LOCAL", "RayError", "import_ray", "missing_ray", "ray_map", "ray_scope",
           "ray_session"]

#: How to get Ray: said by every ``--ray`` run without it.
INSTALL = 'pip install -e ".[distributed]"'
#: The address that starts a local instance instead of joining a cluster.
LOCAL = "local"
#: Ray's switch that keeps a node's addresses on the loopback interface (its name is Ray's: it
#: also turns Ray's clusters off on macOS and Windows, where that is the default).
_LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
#: Seconds to wait for a head node's port before giving up (Ray itself retries for minutes).
CONNECT_TIMEOUT_S = 5.0


class RayError(RuntimeError):
    """A ``--ray`` run that cannot start: Ray missing, or the cluster not reachable (a one-line
    message)."""


def _on_loopback(address: str) -> bool:
    """Whether ``address`` (``"local"``, ``auto`` or ``HOST:PORT``) is this machine's loopback
    interface: a local instance, or a cluster started with ``--node-ip-address 127.0.0.1``."""
    if address == LOCAL:
        return True
    host = address.removeprefix("ray://").rpartition(":")[0] or address
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def missing_ray() -> str | None:
    """Why ``--ray`` cannot run here (None when Ray is installed)."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return f"--ray needs Ray, which is not installed: {INSTALL}"
    return None


def import_ray(address: str = LOCAL) -> Any:
    """The ``ray`` module (:class:`RayError` when it is not installed). Imported for a loopback
    address (``"local"``, ``127.0.0.1:PORT``), Ray keeps the node's addresses on 127.0.0.1, so a
    local instance listens on no other interface (Ray reads the setting once, at its import: it
    holds for the process)."""
    if "ray" not in sys.modules and _on_loopback(address):
        # Read by Ray when it is imported and by the processes it starts.
        os.environ.setdefault(_LOOPBACK_ENV, "0")
    why = missing_ray()
    if why is not None:
        raise RayError(why)
    import ray

    return ray


def _check_reachable(address: str) -> None:
    """:class:`RayError` unless a head node answers at ``HOST:PORT`` (Ray would retry for
    minutes); ``auto`` and ``ray://`` addresses are left to Ray."""
    if address == "auto" or address.startswith("ray://"):
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise RayError(f"--ray {address}: give HOST:PORT of a Ray head node (`ray start --head` "
                       "prints it), auto, or no address for a local instance")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise RayError(f"--ray {address}: no Ray head node answers there "
                       f"({exc.strerror or exc}); start one with `ray start --head`") from None


@contextlib.contextmanager
def ray_session(address: str = LOCAL, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray, initialised for the ``with`` block: a local instance on 127.0.0.1 (``num_cpus``
    CPUs, default all of this machine's; dashboard off) shut down at the end, or a connection
    to the cluster at ``address``, closed at the end (the cluster keeps running). Inside a
    session that is already open (``ray.is_initialized()``), that one is used and left open."""
    ray = import_ray(address)
    if ray.is_initialized():
        yield ray
        return
    common = dict(logging_level="WARNING", log_to_driver=True)
    try:
        if address == LOCAL:
            ray.init(address="local", _node_ip_address="127.0.0.1", include_dashboard=False,
                     num_cpus=num_cpus, **common)
        else:
            _check_reachable(address)
            ray.init(address=address, **common)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        if isinstance(exc, RayError):
            raise
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise RayError(f"--ray {address}: cannot start Ray: {first}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


#: The address of the :func:`ray_scope` in force (None outside one) and whether it opened one.
_scope: dict[str, Any] = {"address": None, "stack": None}


@contextlib.contextmanager
def ray_scope(address: str | None) -> Iterator[None]:
    """A command's Ray session, opened by its first :func:`ray_map` (so arguments are checked
    before Ray starts) and closed at the end of the ``with`` block; nothing when ``address``
    is None."""
    if address is None:
        yield
        return
    import_ray(address)                  # RayError before anything runs
    previous = dict(_scope)
    _scope.update(address=address, stack=contextlib.ExitStack())
    try:
        yield
    finally:
        stack = _scope["stack"]
        _scope.update(previous)
        stack.close()


def _session(address: str) -> contextlib.AbstractContextManager[Any]:
    """The session a :func:`ray_map` runs in: the scope's (opened now if it is not yet), else
    one for this call alone."""
    if _scope["stack"] is not None and _scope["address"] == address:
        ray = import_ray(address)
        if not ray.is_initialized():
            _scope["stack"].enter_context(ray_session(address))
        return contextlib.nullcontext(ray)
    return ray_session(address)


def _apply(fn: Callable[[Any], Any], item: Any) -> Any:
    """One item in a Ray worker."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    return fn(item)


def ray_map(fn: Callable[[Any], Any], items: Iterable[Any], max_in_flight: int | None = None,
            address: str = LOCAL, *, desc: str = "", unit: str = "ep", progress: bool = True,
            leave: bool = True) -> list[Any]:
    """``[fn(x) for x in items]`` as Ray tasks (one CPU each) on the cluster at ``address``,
    with at most ``max_in_flight`` at once (None: as many as the cluster has CPUs for); the
    results in the order of ``items``. ``fn`` and the items must pickle (a module-level function
    or an instance of a module-level class: the workers import it, so the cluster's nodes need
    this package installed)."""
    from .progress import progress_bar

    items = list(items)
    with _session(address) as ray:
        task = ray.remote(num_cpus=1)(_apply)
        fn_ref = ray.put(fn)
        refs: list[Any] = []
        waiting: list[Any] = []
        cap = len(items) if max_in_flight is None else max(1, max_in_flight)
        with progress_bar(total=len(items), desc=desc, unit=unit, leave=leave,
                          disable=not progress) as bar:
            for item in items:
                if len(waiting) >= cap:
                    done, waiting = ray.wait(waiting, num_returns=1)
                    bar.update(len(done))
                ref = task.remote(fn_ref, item)
                refs.append(ref)
                waiting.append(ref)
            while waiting:
                done, waiting = ray.wait(waiting, num_returns=1)
                bar.update(len(done))
        return list(ray.get(refs))


def with_ray_scope(cmd: Callable[[Any], int]) -> Callable[[Any], int]:
    """A ``blindgrasp`` command that runs in the :func:`ray_scope` of its ``--ray`` argument:
    without Ray installed, or with a cluster that cannot be reached, it prints one line and
    exits 2."""

    @functools.wraps(cmd)
    def run(args: Any) -> int:
        address = getattr(args, "ray", None)
        try:
            with ray_scope(address):
                return cmd(args)
        except RayError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2

    return run
