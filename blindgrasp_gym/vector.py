"""``BlindGraspVectorEnv``: the vector env registered for the simulated ids, what
``gymnasium.make_vec(id, n)`` builds by default (``vectorization_mode="vector_entry_point"``).

A BlindGrasp step is about 0.1 ms of work, so a vector env that exchanges pickled steps with
worker processes through pipes (Gymnasium's ``AsyncVectorEnv``) spends most of each step on the
exchange (docs/scaling.md has the measured breakdown). This one keeps Gymnasium's semantics and
cuts the exchange:

* sub-env 0 steps in the calling process while the others step in worker processes (one each),
  so ``n`` sub-envs take ``n`` processes, not ``n + 1``, and the caller works instead of waiting;
* actions, observations, rewards and flags pass through shared memory, and so do the numeric
  info entries (:class:`~blindgrasp_gym.info_batch.InfoLayout`); a pipe carries only what does
  not fit: resets, ``call`` / ``get_attr`` / ``set_attr``, an info whose keys or types changed
  (an episode's first step after an autoreset, ``final_obs``), and info values that are not
  numbers when they change (a failure reason, the filter's report objects);
* the processes signal each other with semaphores, polling for up to ``spin_s`` seconds before
  they sleep (waking a sleeping process costs tens of microseconds on a virtual machine), and
  only while the waits are that short (on a loaded machine polling takes the CPU the other
  process needs).

Semantics, as ``SyncVectorEnv`` / ``AsyncVectorEnv``: ``autoreset_mode`` (next-step, the
default, same-step with ``final_obs`` / ``final_info``, or disabled with ``reset_mask``), seeds
``seed + i`` (or one per sub-env), infos batched as ``VectorEnv._add_info`` batches them (every
privileged key, nested dicts such as the filter's report, ``_key`` masks), fresh arrays from
``step`` and ``reset``, sub-env errors raised in the caller with their type, ``step_async`` /
``step_wait`` (sub-env 0 steps in ``step_wait``), ``call``, ``get_attr``, ``set_attr`` and
``render``. A sub-env's error carries a note naming its index (and a worker's traceback).

**Thread backend** (``backend="thread"``): the other sub-envs step in worker threads of the
calling process instead, with the same protocol (:func:`_serve` is the worker either way): the
"shared" arrays are plain memory, the semaphores ``queue.SimpleQueue``-based and the pipe a pair
of queues that pass objects as they are, unpickled. MuJoCo's bindings release the GIL inside
``mj_step`` (six substeps, most of a step), so those overlap; everything else a step runs holds
the GIL and serializes: the Python parts, the compiled snapshot (``_snapshot.c`` does not release
the GIL), the safety filter's NumPy work and QP solve, ``MjSpec.compile`` (measured: a Python
thread makes no progress during it). Each sub-env is built in the thread that steps it and
shares no mutable object with another (no array, MjModel, MjData, RNG or solver: each env builds
its own models; ``tests/test_vector_envs.py`` walks the sub-envs' object graphs). Threads never
poll (a polling thread would hold the GIL), so ``spin_s`` and ``context`` are refused there.

Keyword arguments besides the env's own (which ``make_vec`` passes through):

* ``env_wrappers``: callables applied to each sub-env in order, e.g. ``[GraspSafetyFilter]``
  (``make_vec``'s ``wrappers=`` is refused in this mode by Gymnasium);
* ``autoreset_mode``: a ``gymnasium.vector.AutoresetMode`` or its value;
* ``backend``: ``"process"`` (the default) or ``"thread"``; anything else is a ``ValueError``.
  Measured with ``benchmarks/bench_scaling.py --parts vector`` (docs/scaling.md, "Thread
  backend"), on a loaded 2-CPU machine only: for 2 plain sub-envs threads did not beat
  processes (a tie, a loss, a win within the spread), so processes stay the default (their
  1 ms poll also saves the wake-ups whenever a CPU is free, which a thread cannot do); with the
  safety filter threads were ahead in every run, with 4 sub-envs in two runs of three;
* ``context`` (processes only): the multiprocessing start method (None: the default, as
  ``AsyncVectorEnv``, but ``"spawn"`` with a ``render_mode``: sub-env 0 renders in this
  process, and a process forked after it made its OpenGL context hangs in its own);
* ``spin_s`` (processes only): how long a waiting process polls before it sleeps, while
  polling pays off (None: 1 ms when every process can have a CPU of its own, else 0; a poll
  that fails switches polling off for the next 64 waits).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium import Env, spaces
from gymnasium.error import AlreadyPendingCallError, NoAsyncCallError
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import CloudpickleWrapper, batch_space, iterate

from .info_batch import InfoLayout

__all__ = ["BlindGraspVectorEnv", "BACKENDS"]

# the control fields of a sub-env: the command, the action's dtype, then what its step returned
_CMD, _ADTYPE, _REWARD, _TERMINATED, _TRUNCATED, _STATUS = range(6)
_STEP, _STEP_PIPE, _PIPE = 1.0, 2.0, 3.0                  # commands
_INFO_PIPE, _OBJECTS_PIPE, _ERROR = 1, 2, 4               # status bits of a step
_ACTION_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))
DEFAULT_BACKEND = "process"
INFO_BYTES_PER_ENV = 1 << 16       # room for the numeric info entries of a sub-env
_FORBIDDEN_CALLS = ("reset", "step", "close", "set_attr")
BACKENDS = ("thread", "process")


class _Waiter:
    """Acquires semaphores, polling up to ``spin_s`` seconds first while polling pays off. A
    poll that ends without the semaphore (the other process was busy, or had no CPU because
    polling took it) switches polling off for the next ``BACKOFF`` waits, after which one wait
    polls again to probe. On a quiet machine with a CPU per process the polls succeed and stay
    on; on a loaded one they are off but for the probes, so polling never keeps a CPU from the
    process it waits for."""

    BACKOFF = 64

    def __init__(self, spin_s: float):
        self.spin_s = spin_s
        self.off = 0                     # waits left that sleep at once

    def acquire(self, sem: Any, timeout: float) -> bool:
        if self.spin_s <= 0.0:
            return sem.acquire(timeout=timeout)
        if sem.acquire(False):
            return True
        if self.off == 0:
            end = time.perf_counter() + self.spin_s
            while time.perf_counter() < end:
                if sem.acquire(False):
                    return True
            self.off = self.BACKOFF
        else:
            self.off -= 1
        return sem.acquire(timeout=timeout)


class _ThreadSemaphore:
    """A counting semaphore between threads of one process with ``_Waiter``'s calls
    (``acquire(False)``, ``acquire(timeout=...)``, ``release()``), on ``queue.SimpleQueue``
    (C): a release and a blocking acquire cost about what a lock's do, where
    ``threading.Semaphore`` goes through a Python-level condition."""

    __slots__ = ("_queue",)

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()

    def release(self) -> None:
        self._queue.put(None)

    def acquire(self, block: bool = True, timeout: float | None = None) -> bool:
        try:
            self._queue.get(block, timeout)
        except queue.Empty:
            return False
        return True


_NOTHING = object()


class _ThreadPipe:
    """One end of a duplex channel between two threads with the methods of
    ``multiprocessing.connection.Connection`` that the vector env uses (``send``, ``recv``,
    ``poll``, ``close``); objects pass as they are, not pickled."""

    def __init__(self, inbox: queue.SimpleQueue, outbox: queue.SimpleQueue):
        self._inbox, self._outbox, self._held = inbox, outbox, _NOTHING

    @classmethod
    def pair(cls) -> tuple[_ThreadPipe, _ThreadPipe]:
        a: queue.SimpleQueue = queue.SimpleQueue()
        b: queue.SimpleQueue = queue.SimpleQueue()
        return cls(a, b), cls(b, a)

    def send(self, obj: Any) -> None:
        self._outbox.put(obj)

    def recv(self) -> Any:
        if self._held is not _NOTHING:
            obj, self._held = self._held, _NOTHING
            return obj
        return self._inbox.get()

    def poll(self, timeout: float = 0.0) -> bool:
        if self._held is not _NOTHING:
            return True
        try:
            self._held = self._inbox.get(True, timeout)
        except queue.Empty:
            return False
        return True

    def close(self) -> None:
        pass


def _same_objects(new: list[Any], old: list[Any] | None) -> bool:
    """Whether the info values that are not numbers are those sent last: immutable ones
    (None, strings) compare by value, anything else counts as new."""
    if old is None or len(new) != len(old):
        return False
    for a, b in zip(new, old):
        if not (a is b and (a is None or type(a) is str)
                or type(a) is str and type(b) is str and a == b):
            return False
    return True


class _SubEnv:
    """One sub-env with the vector env's autoreset rule (as in Gymnasium's vector envs)."""

    def __init__(self, env: Env, mode: AutoresetMode):
        self.env, self.mode, self.autoreset = env, mode, False

    def reset(self, seed: int | None, options: dict | None) -> tuple[Any, dict]:
        self.autoreset = False
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        if self.mode == AutoresetMode.NEXT_STEP:
            if self.autoreset:
                obs, info = self.env.reset()
                reward, terminated, truncated = 0.0, False, False
            else:
                obs, reward, terminated, truncated, info = self.env.step(action)
            self.autoreset = bool(terminated or truncated)
        elif self.mode == AutoresetMode.SAME_STEP:
            obs, reward, terminated, truncated, info = self.env.step(action)
            if terminated or truncated:
                reset_obs, reset_info = self.env.reset()
                info = {"final_info": info, "final_obs": obs, **reset_info}
                obs = reset_obs
        else:
            obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, info

    def call(self, name: str, args: tuple, kwargs: dict) -> Any:
        if name in _FORBIDDEN_CALLS:
            raise ValueError(f"call({name!r}): use the vector env's {name} instead")
        attr = self.env.get_wrapper_attr(name)
        return attr(*args, **kwargs) if callable(attr) else attr


class _Shared:
    """The shared arrays of ``n`` sub-envs: control rows, actions, observations, info block."""

    def __init__(self, raws: tuple, n: int, m: int, obs_space: spaces.Box):
        ctrl, act, obs, info = raws
        self.raws = raws
        self.ctrl = np.frombuffer(ctrl, np.float64).reshape(6, n)     # a row per field
        self.actions = np.frombuffer(act, np.float64).reshape(n, m)
        self.obs = np.frombuffer(obs, obs_space.dtype).reshape((n, *obs_space.shape))
        self.info = np.frombuffer(info, np.uint8)

    @classmethod
    def allocate(cls, alloc: Callable[[int], Any], n: int, m: int,
                 obs_space: spaces.Box) -> _Shared:
        """``alloc(nbytes)``: a multiprocessing context's shared ``RawArray`` between
        processes, a ``bytearray`` between threads."""
        obs_bytes = n * int(np.prod(obs_space.shape)) * obs_space.dtype.itemsize
        raws = (alloc(n * 6 * 8), alloc(n * m * 8), alloc(max(obs_bytes, 1)),
                alloc(n * INFO_BYTES_PER_ENV))
        return cls(raws, n, m, obs_space)


def _worker(index: int, n: int, make_env: Callable[[], Env], mode: AutoresetMode, pipe: Any,
            parent_pipe: Any, go: Any, done: Any, raws: tuple, spaces_expected: tuple,
            spin_s: float) -> None:
    """A worker process: :func:`_serve`, until ``close`` or the calling process is gone."""
    parent_pipe.close()
    parent = mp.parent_process()
    _serve(index, n, make_env, mode, pipe, go, done, raws, spaces_expected, spin_s,
           None if parent is None else parent.is_alive)


def _serve(index: int, n: int, make_env: Callable[[], Env], mode: AutoresetMode, pipe: Any,
           go: Any, done: Any, raws: tuple, spaces_expected: tuple, spin_s: float,
           caller_alive: Callable[[], bool] | None) -> None:
    """A worker, process or thread: sub-env ``index``, stepped when ``go`` is released,
    answering in the shared arrays (and on ``pipe`` for what does not fit there). It ends on
    ``close``, or when ``caller_alive()`` turns false."""
    where = "thread" if isinstance(pipe, _ThreadPipe) else "process"
    try:
        env = make_env()
        ok = (env.observation_space == spaces_expected[0],
              env.action_space == spaces_expected[1])
    except Exception as exc:                       # noqa: BLE001 (the caller raises it)
        _send_error(pipe, (_with_trace(exc, index, where), False))
        return
    pipe.send((ok, True))
    sub = _SubEnv(env, mode)
    m = int(np.prod(spaces_expected[1].shape))
    shared = _Shared(raws, n, m, spaces_expected[0])
    ctrl, action, obs_row = shared.ctrl[:, index], shared.actions[index], shared.obs[index]
    layout, write, sent = None, None, None
    waiter = _Waiter(spin_s)
    try:
        while True:
            while not waiter.acquire(go, 1.0):
                if caller_alive is not None and not caller_alive():
                    return
            cmd = ctrl[_CMD]
            if cmd == _PIPE:
                name, payload = pipe.recv()
                if name == "close":
                    pipe.send((None, True))
                    return
                try:
                    if name == "reset":
                        obs, result = sub.reset(*payload)
                        obs_row[...] = obs
                    elif name == "reset-noop":
                        result = {}
                    elif name == "layout":
                        layout, sent = payload, None
                        write = None if layout is None else layout.writer(shared.info, index)
                        result = None
                    elif name == "call":
                        result = sub.call(*payload)
                    else:                                        # "set_attr"
                        sub.env.set_wrapper_attr(*payload)
                        result = None
                    pipe.send((result, True))
                except Exception as exc:           # noqa: BLE001 (the caller raises it)
                    _send_error(pipe, (_with_trace(exc, index, where), False))
                continue
            try:
                a = (action.astype(_ACTION_DTYPES[int(ctrl[_ADTYPE])]) if cmd == _STEP
                     else pipe.recv())
                obs, reward, terminated, truncated, info = sub.step(a)
                obs_row[...] = obs
            except Exception as exc:               # noqa: BLE001 (the caller raises it)
                ctrl[_STATUS] = _ERROR
                done.release()
                _send_error(pipe, _with_trace(exc, index, where))
                continue
            ctrl[_REWARD], ctrl[_TERMINATED], ctrl[_TRUNCATED] = reward, terminated, truncated
            objects = write(info) if write is not None else None
            if objects is None:
                status = _INFO_PIPE
            elif _same_objects(objects, sent):
                status = 0
            else:
                status, sent = _OBJECTS_PIPE, objects
            ctrl[_STATUS] = status
            done.release()                   # then the pipe: a big message cannot block it
            if status == _INFO_PIPE:
                pipe.send(info)
            elif status == _OBJECTS_PIPE:
                pipe.send(objects)
    except (KeyboardInterrupt, EOFError, BrokenPipeError):
        pass
    finally:
        env.close()


def _with_trace(exc: BaseException, index: int, where: str) -> BaseException:
    """``exc`` with the sub-env's index and, from a worker, its traceback as a note (Python
    3.11+), to be raised in the caller."""
    if hasattr(exc, "add_note"):
        if where == "caller":
            exc.add_note(f"in sub-env {index} of a BlindGraspVectorEnv (the calling thread)")
        else:
            exc.add_note(f"in sub-env {index} of a BlindGraspVectorEnv (its worker {where}):\n"
                         + traceback.format_exc())
    return exc


def _send_error(pipe: Any, message: Any) -> None:
    """Send an error (or an answer holding one); one that does not pickle goes as a
    RuntimeError with its text."""
    try:
        pipe.send(message)
    except Exception:                              # noqa: BLE001 (the pickling failed)
        exc = message[0] if isinstance(message, tuple) else message
        text = RuntimeError(f"{type(exc).__name__}: {exc}")
        pipe.send((text, False) if isinstance(message, tuple) else text)


class _EnvFactory:
    """Builds one sub-env: ``BlindGraspEnv(**env_kwargs)`` then each wrapper in order."""

    def __init__(self, env_kwargs: dict[str, Any], wrappers: Sequence[Callable[[Env], Env]]):
        self.env_kwargs, self.wrappers = env_kwargs, tuple(wrappers)

    def __call__(self) -> Env:
        from .envs.blind_grasp import BlindGraspEnv

        env: Env = BlindGraspEnv(**self.env_kwargs)
        for wrap in self.wrappers:
            env = wrap(env)
        return env


class BlindGraspVectorEnv(VectorEnv):
    """``num_envs`` BlindGrasp envs stepped in parallel: sub-env 0 in this process, the others
    in worker processes (``backend="process"``, the default) or worker threads
    (``backend="thread"``), exchanging through shared memory (see the module docstring)."""

    def __init__(self, num_envs: int = 1, *, env_wrappers: Sequence[Callable[[Env], Env]] = (),
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 backend: str = DEFAULT_BACKEND, context: str | None = None,
                 spin_s: float | None = None, **env_kwargs: Any):
        self.closed = True                # until every worker answered (close() and __del__)
        self._workers: list[Any] = []     # a Process or a Thread per sub-env but the first
        self._pipes: list[Any] = []
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}, got "
                             f"{backend!r}")
        self.backend = backend
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        self.num_envs = n = int(num_envs)
        self.autoreset_mode = (autoreset_mode if isinstance(autoreset_mode, AutoresetMode)
                               else AutoresetMode(autoreset_mode))
        threads = backend == "thread"
        if threads and (context is not None or spin_s):
            raise ValueError("context and spin_s are options of backend='process' (threads "
                             "never poll: a polling thread would hold the GIL)")
        if spin_s is None:
            cpus = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                    else os.cpu_count() or 1)
            spin_s = 1e-3 if n <= cpus and not threads else 0.0
        self.spin_s = float(spin_s)
        self._waiter = _Waiter(self.spin_s)
        make_env = _EnvFactory(env_kwargs, env_wrappers)
        local = make_env()
        self._local = _SubEnv(local, self.autoreset_mode)
        self.metadata = {**local.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = local.render_mode
        self.single_observation_space = local.observation_space
        self.single_action_space = local.action_space
        if not isinstance(local.observation_space, spaces.Box) or \
                not isinstance(local.action_space, spaces.Box):
            local.close()
            raise TypeError("BlindGraspVectorEnv needs Box observation and action spaces")
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self._m = m = int(np.prod(self.single_action_space.shape))
        expected = (self.single_observation_space, self.single_action_space)
        if threads:
            self._shared = sh = _Shared.allocate(bytearray, n, m, self.single_observation_space)
            self._go = [_ThreadSemaphore() for _ in range(n)]
            self._done = [_ThreadSemaphore() for _ in range(n)]
            for i in range(1, n):
                parent, child = _ThreadPipe.pair()
                thread = threading.Thread(
                    target=_serve, name=f"BlindGraspVectorEnv-{i}", daemon=True,
                    args=(i, n, make_env, self.autoreset_mode, child, self._go[i],
                          self._done[i], sh.raws, expected, 0.0, threading.main_thread().is_alive))
                thread.start()
                self._pipes.append(parent)
                self._workers.append(thread)
        else:
            if context is None and self.render_mode is not None:
                context = "spawn"  # a forked child cannot use an OpenGL context sub-env 0 makes
            ctx = mp.get_context(context)
            self._shared = sh = _Shared.allocate(lambda size: ctx.RawArray("B", size), n, m,
                                                 self.single_observation_space)
            self._go = [ctx.Semaphore(0) for _ in range(n)]
            self._done = [ctx.Semaphore(0) for _ in range(n)]
            for i in range(1, n):
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_worker, name=f"BlindGraspVectorEnv-{i}", daemon=True,
                                   args=(i, n, CloudpickleWrapper(make_env), self.autoreset_mode,
                                         child, parent, self._go[i], self._done[i], sh.raws,
                                         expected, self.spin_s))
                proc.start()
                child.close()
                self._pipes.append(parent)
                self._workers.append(proc)
        self.closed = False
        try:
            for i in range(1, n):
                result, ok = self._recv(i)
                if not ok:
                    raise result
                if not all(result):
                    raise RuntimeError(f"sub-env {i} has other observation or action spaces "
                                       "than sub-env 0")
        except BaseException:
            self.close(terminate=True)
            raise
        self._layout = None
        self._ended = np.zeros(n, dtype=bool)         # next-step autoreset: these reset next
        self._pending: tuple | None = None            # sub-env 0's action between step_async
        #                                               and step_wait
        self._write0: Callable[[dict], list | None] | None = None
        self._objects: list[list[Any] | None] = [None] * n

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._check_idle()
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"If seeds are passed as a list the length must match "
                                 f"num_envs={n} but got length={len(seeds)}.")
        mask = np.ones(n, dtype=bool)
        if options is not None and "reset_mask" in options:
            options = dict(options)
            mask = options.pop("reset_mask")
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,):
                raise TypeError(f"options['reset_mask'] must be a numpy bool array of shape "
                                f"({n},), got {mask!r}")
            if not mask.any():
                raise ValueError("options['reset_mask'] must reset at least one sub-env")
        for i in range(1, n):
            self._send(i, ("reset", (seeds[i], options)) if mask[i] else ("reset-noop", None))
        infos: list[dict] = [{}] * n
        error = None
        if mask[0]:
            try:
                obs0, infos[0] = self._local.reset(seeds[0], options)
                self._shared.obs[0] = obs0
            except Exception as exc:               # noqa: BLE001 (raised below)
                error = _with_trace(exc, 0, "caller")
        results = self._receive_all(error)
        self._ended[mask] = False
        batched: dict[str, Any] = {}
        for i in range(n):
            batched = self._add_info(batched, results[i] if i else infos[0], i)
        return self._shared.obs.copy(), batched

    # ------------------------------------------------------------------ step
    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        self.step_async(actions)
        return self.step_wait()

    def step_async(self, actions: Any) -> None:
        """Start the step of the worker processes' sub-envs (sub-env 0 steps in
        :meth:`step_wait`, in this process), as ``AsyncVectorEnv.step_async``."""
        self._check_idle()
        n, sh = self.num_envs, self._shared
        fast = (isinstance(actions, np.ndarray) and actions.shape == (n, self._m)
                and actions.dtype in _ACTION_DTYPES)
        if fast:
            sh.actions[1:] = actions[1:]
            sh.ctrl[_ADTYPE, 1:] = _ACTION_DTYPES.index(actions.dtype)
            sh.ctrl[_CMD, 1:] = _STEP
            first = actions[0].copy()
        else:
            rows = list(iterate(self.action_space, actions))
            sh.ctrl[_CMD, 1:] = _STEP_PIPE
            first = rows[0]
        for i in range(1, n):
            if not fast:
                self._pipes[i - 1].send(rows[i])
            self._go[i].release()
        self._pending = (first,)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                 dict[str, Any]]:
        """Step sub-env 0, collect the others' steps and return the batch."""
        self._check_open()
        if self._pending is None:
            raise NoAsyncCallError("Calling `step_wait` without any prior call to `step_async`.",
                                   "step")
        (first,), self._pending = self._pending, None
        n, sh = self.num_envs, self._shared
        error: BaseException | None = None
        objects: list[list[Any] | None] = [None] * n
        direct: list[dict | None] = [None] * n
        try:
            obs0, reward0, term0, trunc0, info0 = self._local.step(first)
            sh.obs[0] = obs0
            sh.ctrl[_REWARD:_TRUNCATED + 1, 0] = reward0, term0, trunc0
            objects[0] = self._write0(info0) if self._write0 is not None else None
            if objects[0] is None:
                direct[0] = info0
        except Exception as exc:                   # noqa: BLE001 (raised below)
            error = _with_trace(exc, 0, "caller")
        for i in range(1, n):
            self._wait_done(i)
            status = int(sh.ctrl[_STATUS, i])
            pipe = self._pipes[i - 1]
            if status & _ERROR:
                exc = pipe.recv()
                error = error or exc
            elif status & _INFO_PIPE:
                direct[i] = pipe.recv()
            else:
                if status & _OBJECTS_PIPE:
                    self._objects[i] = pipe.recv()
                objects[i] = self._objects[i]
        if error is not None:
            raise error
        obs = sh.obs.copy()
        rewards = sh.ctrl[_REWARD].copy()
        terminations = sh.ctrl[_TERMINATED] != 0.0
        truncations = sh.ctrl[_TRUNCATED] != 0.0
        if self._layout is not None and all(d is None for d in direct):
            info = self._stack(objects)
        else:
            info = {}
            for i in range(n):
                d = direct[i] if direct[i] is not None else \
                    self._layout.read(sh.info, i, objects[i])
                info = self._add_info(info, d, i)
            if self.autoreset_mode == AutoresetMode.NEXT_STEP:   # reset infos: one step each
                direct = [None if e else d for d, e in zip(direct, self._ended)]
            self._maybe_new_layout(direct, sum(o is not None for o in objects))
        self._ended = terminations | truncations
        return obs, rewards, terminations, truncations, info

    def _maybe_new_layout(self, direct: list[dict | None], fitted: int) -> None:
        """Take the layout of the first info that did not fit (``direct``; None where one
        fitted or was an autoreset's) when more did not than ``fitted``: a first step, or keys
        that changed for good."""
        missed = [d for d in direct if d is not None]
        if len(missed) <= fitted:
            return
        layout = InfoLayout.of(missed[0], self.num_envs)
        if layout is None or layout.nbytes > self._shared.info.size or layout == self._layout:
            return
        for i in range(1, self.num_envs):
            self._send(i, ("layout", layout))
        self._receive_all()
        self._layout = layout
        self._write0 = layout.writer(self._shared.info, 0)
        self._stack = layout.stacker(self._shared.info)
        self._objects = [None] * self.num_envs

    # ------------------------------------------------------------------ the exchange
    def _send(self, i: int, message: tuple) -> None:
        """A command for worker ``i`` through its pipe; its answer comes by :meth:`_receive`."""
        self._shared.ctrl[_CMD, i] = _PIPE
        self._pipes[i - 1].send(message)
        self._go[i].release()

    def _receive_all(self, error: BaseException | None = None) -> list[Any]:
        """Every worker's answer to the last command (index 0: None, the caller's own), raising
        ``error`` (the caller's sub-env's) or else the first worker's error after all
        answered."""
        results: list[Any] = [None]
        for i in range(1, self.num_envs):
            result, ok = self._recv(i)
            if not ok:
                error = error or result
            results.append(result)
        if error is not None:
            raise error
        return results

    def _recv(self, i: int) -> Any:
        pipe, worker = self._pipes[i - 1], self._workers[i - 1]
        try:
            while not pipe.poll(1.0):
                if not worker.is_alive():
                    raise EOFError
            return pipe.recv()
        except EOFError:
            raise self._worker_ended(i) from None

    def _wait_done(self, i: int) -> None:
        done, worker = self._done[i], self._workers[i - 1]
        while not self._waiter.acquire(done, 1.0):
            if not worker.is_alive():
                raise self._worker_ended(i)

    def _worker_ended(self, i: int) -> RuntimeError:
        worker = self._workers[i - 1]
        worker.join(timeout=1.0)
        if self.backend == "thread":
            return RuntimeError(f"the worker thread of sub-env {i} ended")
        return RuntimeError(f"the worker process of sub-env {i} ended (exit code "
                            f"{worker.exitcode})")

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("the vector env is closed")

    def _check_idle(self) -> None:
        self._check_open()
        if self._pending is not None:
            raise AlreadyPendingCallError("a step is pending: call `step_wait` first", "step")

    # ------------------------------------------------------------------ attributes
    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """``name(*args, **kwargs)`` on every sub-env (or the attribute, if not callable)."""
        self._check_idle()
        for i in range(1, self.num_envs):
            self._send(i, ("call", (name, args, kwargs)))
        error, first = None, None
        try:
            first = self._local.call(name, args, kwargs)
        except Exception as exc:                   # noqa: BLE001 (raised below)
            error = _with_trace(exc, 0, "caller")
        rest = self._receive_all(error)[1:]
        return (first, *rest)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        return self.call(name)

    def set_attr(self, name: str, values: Any) -> None:
        self._check_idle()
        if not isinstance(values, (list, tuple)):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError(f"Values must be a list or tuple with length equal to the number "
                             f"of environments. Got `{len(values)}` values for "
                             f"{self.num_envs} environments.")
        for i in range(1, self.num_envs):
            self._send(i, ("set_attr", (name, values[i])))
        self._local.env.set_wrapper_attr(name, values[0])
        self._receive_all()

    def render(self) -> tuple[Any, ...] | None:
        return self.call("render")

    @property
    def np_random_seed(self) -> tuple[int, ...]:
        return self.get_attr("np_random_seed")

    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        return self.get_attr("np_random")

    # ------------------------------------------------------------------ workers
    @property
    def processes(self) -> list[Any]:
        """The worker processes (``backend="process"``; none with threads)."""
        return self._workers if self.backend == "process" else []

    @property
    def threads(self) -> list[threading.Thread]:
        """The worker threads (``backend="thread"``; none with processes)."""
        return self._workers if self.backend == "thread" else []

    # ------------------------------------------------------------------ close
    def close_extras(self, terminate: bool = False, **kwargs: Any) -> None:
        """Close the workers (a process that does not answer is terminated; a thread cannot
        be, so a thread is always asked to close, ``terminate`` or not) and sub-env 0."""
        threads = self.backend == "thread"
        for i, (pipe, worker) in enumerate(zip(self._pipes, self._workers), start=1):
            if threads and sys.is_finalizing():
                continue                             # daemon threads are being stopped
            if worker is threading.current_thread():  # collected in this worker thread: it
                self._send(i, ("close", None))        # ends on the close, once this returns
                continue
            if (threads or not terminate) and worker.is_alive():
                try:
                    self._send(i, ("close", None))
                    if pipe.poll(5.0):
                        pipe.recv()
                except (BrokenPipeError, EOFError, OSError):
                    pass
            worker.join(timeout=5.0 if threads or not terminate else 0)
            if not threads and worker.is_alive():
                worker.terminate()
                worker.join()
            pipe.close()
        if hasattr(self, "_local"):
            self._local.env.close()

    def close(self, **kwargs: Any) -> None:
        if self.closed and not self._workers:
            return
        self.close_extras(**kwargs)
        self._workers, self._pipes = [], []
        self.closed = True

    def __del__(self) -> None:
        if not getattr(self, "closed", True) or getattr(self, "_workers", None):
            self.close(terminate=True)
