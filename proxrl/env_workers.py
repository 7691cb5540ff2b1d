"""The fast vector step split over processes: ``TrainConfig.env_processes``.

:class:`ProcessVectorEnv` holds ``num_envs`` envs of a task :mod:`proxrl.fast_mujoco` steps, cut into
``processes`` contiguous slices. Slice 0 is a :class:`~proxrl.fast_mujoco.MujocoVectorEnv` in this
process; every other slice is a ``MujocoVectorEnv`` in its own worker process. One vector step:

1. write the actions of every worker's envs into its shared buffer and wake it (one short message);
2. step slice 0 here while the workers step theirs, each on its own core;
3. wait for every worker, read its observations, rewards, terminations, truncations and final
   observations from the shared buffer.

Each env is stepped by exactly the calls it gets in one process (its own ``gym.make`` env, its RNG,
its ``TimeLimit``), so the outputs are bit-identical to ``MujocoVectorEnv`` and to Gymnasium's
``SyncVectorEnv`` (tests/test_env_workers.py); only the time changes. Threads cannot do this: every
``mj_step`` call gives up and takes back the GIL, and on 2 cores those hand-offs cost more than the
physics they overlap (measured in docs/performance.md).

Workers are plain subprocesses (``python -c`` with :data:`_BOOT`), not ``multiprocessing``: they import
only this module, :mod:`proxrl.fast_mujoco`, Gymnasium and MuJoCo (not JAX, not the caller's
``__main__``), and talk over a socket pair with a memory-mapped file for the arrays. A worker whose
parent goes away exits at its next read. POSIX only (the socket and the file are passed as fds).
"""

from __future__ import annotations

import contextlib
import json
import mmap
import os
import pickle
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
import numpy as np

from proxrl.errors import ProxrlError
from proxrl.fast_mujoco import MujocoVectorEnv, env_seeds

__all__ = ["ProcessVectorEnv", "EnvWorkerError", "auto_processes", "AUTO_ENV"]

# set by proxrl reproduce / sweep in the environment of each run they start (they already run one
# training per core): TrainConfig.env_processes="auto" then resolves to this value
AUTO_ENV = "PROXRL_AUTO_ENV_PROCESSES"

# started as ``python -c _BOOT <package dir> <json fds>``: import proxrl.fast_mujoco and this module
# without running proxrl/__init__ (which imports JAX)
_BOOT = (
    "import sys, types; pkg = types.ModuleType('proxrl'); pkg.__path__ = [sys.argv[1]]; "
    "sys.modules['proxrl'] = pkg; from proxrl.env_workers import _worker_main; _worker_main(sys.argv[2])"
)
_STEP = b"s"  # a step request: _STEP + the actions' dtype (numpy dtype.str); anything else is a pickle
SPIN_S = 0.002  # how long a waiting side polls before it blocks (a blocked process wakes up slowly)
# the starved-worker check of ProcessVectorEnv: every WATCH_STEPS vector steps, compare the time spent
# waiting for the workers with the time spent stepping this process's slice; WATCH_STRIKES windows
# in a row of waiting longer mean the workers get no core of their own
WATCH_STEPS = 256
WATCH_STRIKES = 2
# after a move here the workers wait, idle, and get their envs back after RETRY_WINDOWS windows of
# WATCH_STEPS steps; a move here again within RETRY_WINDOWS windows of a move back doubles the wait,
# up to RETRY_MAX_WINDOWS (a machine that stays busy then pays 2 starved windows in every 258 or
# more), and a move back that lasted longer starts the doubling over
RETRY_WINDOWS = 16
RETRY_MAX_WINDOWS = 256


def _recv(conn: Connection, spin_s: float = SPIN_S) -> bytes:
    """``conn.recv_bytes()``, polling for up to ``spin_s`` first: waking a process that sleeps in the
    kernel takes tens of microseconds (more in a VM), as long as a small env step.

    The poll is one ``select.poll`` object for the call, not ``conn.poll()``: that builds a new selector
    each time (``multiprocessing.connection.wait``): 9.2 us a check against 1.6 us here, ~11 checks a vector step."""
    poller = select.poll()
    poller.register(conn.fileno(), select.POLLIN)
    end = time.perf_counter() + spin_s
    while not poller.poll(0) and time.perf_counter() < end:
        pass
    return conn.recv_bytes()


class EnvWorkerError(ProxrlError, RuntimeError):
    """A worker process failed or exited. The message is one line (the worker, and the last line of its
    traceback); the worker's whole traceback is ``worker_traceback`` and a note of the exception, so
    ``proxrl --debug`` shows it while ``proxrl`` prints the one line."""

    def __init__(self, message: str, worker_traceback: str | None = None) -> None:
        super().__init__(message)
        self.worker_traceback = worker_traceback
        if worker_traceback:
            self.add_note("the env worker's traceback:\n" + worker_traceback.rstrip())


def _failed(name: str, worker_traceback: str) -> EnvWorkerError:
    """The error of worker ``name`` whose request failed with ``worker_traceback`` (its last line, the
    exception, goes in the message)."""
    lines = [line for line in worker_traceback.strip().splitlines() if line.strip()]
    last = lines[-1].strip() if lines else "no traceback"
    return EnvWorkerError(f"{name} failed: {last} (proxrl --debug shows the worker's traceback)", worker_traceback)


def _layout(n: int, obs_dim: int, act_dim: int) -> list[tuple[str, tuple[int, ...], str]]:
    """(name, shape, dtype) of the arrays in a worker's shared buffer, float64 first (aligned)."""
    return [
        ("actions", (n, act_dim), "<f8"),  # float64 holds float32/float64 actions exactly
        ("obs", (n, obs_dim), "<f8"),
        ("final_obs", (n, obs_dim), "<f8"),
        ("reward", (n,), "<f8"),
        ("terminated", (n,), "|b1"),
        ("truncated", (n,), "|b1"),
        ("done", (n,), "|b1"),
    ]


def _views(buf: Any, layout: list[tuple[str, tuple[int, ...], str]]) -> dict[str, np.ndarray]:
    out, offset = {}, 0
    for name, shape, dtype in layout:
        a = np.ndarray(shape, dtype, buffer=buf, offset=offset)
        out[name] = a
        offset += a.nbytes
    return out


def _nbytes(layout: list[tuple[str, tuple[int, ...], str]]) -> int:
    return sum(int(np.prod(shape)) * np.dtype(dtype).itemsize for _, shape, dtype in layout)


def _worker_main(arg: str) -> None:
    """A worker: build its MujocoVectorEnv from the first message, then serve steps and commands until
    told to close. ``arg``: JSON with the fds of its socket and of the shared buffer."""
    fds = json.loads(arg)
    # Ctrl-C or a SIGTERM to the process group is the parent's to handle (it checkpoints, then closes us)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    conn = Connection(fds["sock_fd"])
    try:
        env_id, num_envs, kwargs = conn.recv()  # Gymnasium keyword arguments may be any Python objects
        env = MujocoVectorEnv(env_id, num_envs, **kwargs)
        obs_dim, act_dim = env.single_observation_space.shape[0], env.single_action_space.shape[0]
        layout = _layout(num_envs, obs_dim, act_dim)
        with open(fds["buf_fd"], "r+b", buffering=0, closefd=False) as f:
            mem = mmap.mmap(f.fileno(), _nbytes(layout))
        v = _views(mem, layout)
    except BaseException:  # noqa: BLE001 - reported to the parent, which raises it
        conn.send(("error", traceback.format_exc()))
        return
    conn.send(("ready", None))
    while True:
        try:
            msg = _recv(conn)
        except (EOFError, OSError):  # the parent is gone
            break
        try:
            if msg[:1] == _STEP:
                obs, reward, term, trunc, info = env.step(v["actions"].astype(np.dtype(msg[1:].decode())))
                for name, x in (("obs", obs), ("reward", reward)):
                    if x.dtype != np.float64:
                        raise TypeError(f"the {name} is {x.dtype}, the shared buffer float64")
                v["obs"][...], v["reward"][...], v["terminated"][...], v["truncated"][...] = obs, reward, term, trunc
                done = info.get("_final_obs")
                v["done"][...] = False if done is None else done
                if done is not None:
                    v["final_obs"][done] = info["final_obs"][done]
                conn.send_bytes(b"k")
                continue
            cmd, args = pickle.loads(msg)
            if cmd == "close":
                env.close()
                conn.send(("ok", None))
                break
            if cmd == "reset":
                conn.send(("ok", env.reset(seed=args[0], options=args[1])[0]))
            elif cmd == "get_states":
                from proxrl.envstate import get_env_states

                conn.send(("ok", get_env_states(env)))
            elif cmd == "set_states":
                from proxrl.envstate import set_env_states

                set_env_states(env, args)
                conn.send(("ok", None))
            else:
                conn.send(("error", f"unknown command {cmd!r}"))
        except BaseException:  # noqa: BLE001 - reported to the parent, which raises it
            conn.send(("error", traceback.format_exc()))
    mem.close()
    conn.close()


class _Worker:
    """The parent's handle on one worker process and its shared buffer."""

    def __init__(self, env_id: str, lo: int, hi: int, obs_dim: int, act_dim: int, kwargs: dict[str, Any]) -> None:
        self.lo, self.hi, self.name = lo, hi, f"env worker for envs {lo}-{hi - 1} of {env_id}"
        layout = _layout(hi - lo, obs_dim, act_dim)
        shm_dir = "/dev/shm" if os.path.isdir("/dev/shm") else None
        self._file = tempfile.TemporaryFile(dir=shm_dir)  # noqa: SIM115 - lives as long as the worker
        os.ftruncate(self._file.fileno(), _nbytes(layout))
        self._mem = mmap.mmap(self._file.fileno(), _nbytes(layout))
        self.v = _views(self._mem, layout)
        ours, theirs = socket.socketpair()
        fds = {"sock_fd": theirs.fileno(), "buf_fd": self._file.fileno()}
        pkg = os.path.dirname(os.path.abspath(__file__))
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _BOOT, pkg, json.dumps(fds)],
            pass_fds=(theirs.fileno(), self._file.fileno()),
            stdin=subprocess.DEVNULL,
        )
        theirs.close()
        self.conn = Connection(ours.detach())
        self._pending = 0  # requests sent whose answer has not been read yet
        self._ready = True  # the first request is sent before the worker is waited for
        self.send(pickle.dumps((env_id, hi - lo, kwargs)))  # answered by "ready"
        self._ready = False
        self._closed = False

    def wait_ready(self) -> None:
        """Read the worker's answer to its first message ("ready", or the error that stopped it), once.

        The parent does not wait for it after the spawn: the first request does (:meth:`_drain`), so the worker
        starts Python, imports MuJoCo and builds its envs while the parent builds and compiles the learner."""
        if not self._ready:
            self._ready = True
            self.reply()

    def _answer(self) -> bytes:
        try:
            msg = _recv(self.conn)
        except (EOFError, OSError) as e:
            raise EnvWorkerError(f"{self.name} exited (code {self.proc.poll()})") from e
        self._pending -= 1
        return msg

    def reply(self) -> Any:
        kind, value = pickle.loads(self._answer())
        if kind == "error":
            raise _failed(self.name, value)
        return value

    def send(self, msg: bytes) -> None:
        """Send a request, after reading (and dropping) the answers of earlier requests nobody read,
        e.g. of a step interrupted by an exception: every answer then belongs to its request."""
        self._drain()
        try:
            self.conn.send_bytes(msg)
        except OSError as e:
            raise EnvWorkerError(f"{self.name} exited (code {self.proc.poll()})") from e
        self._pending += 1

    def call(self, cmd: str, args: Any = None) -> Any:
        self.send(pickle.dumps((cmd, args)))
        return self.reply()

    def _drain(self) -> None:
        self.wait_ready()  # its answer is the worker's first: read, never dropped
        while self._pending > 0:
            self._answer()

    def start_step(self, actions: np.ndarray, dtype: bytes) -> None:
        self._drain()  # before writing the buffer: the worker may still read it for an unread request
        self.v["actions"][...] = actions
        self.send(_STEP + dtype)

    def finish_step(self) -> None:
        msg = self._answer()
        if msg != b"k":
            kind, value = pickle.loads(msg)
            raise _failed(self.name, value)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self.proc.poll() is None:
                self.call("close")
        except (EnvWorkerError, OSError):
            pass
        self.conn.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.v = {}
        self._mem.close()
        self._file.close()


def _gather(workers: list[_Worker], here: Any, method: str) -> list[Any]:
    """``[here(), w.<method>() for each worker]`` once every worker has been asked: every answer is read
    (so none is left in a socket for the next call) before the first error is raised."""
    out: list[Any] = []
    errors: list[BaseException] = []
    for fn in [here, *(getattr(w, method) for w in workers)]:
        try:
            out.append(fn())
        except BaseException as e:  # noqa: BLE001 - raised below, after the other answers
            errors.append(e)
            out.append(None)
    if errors:
        raise errors[0]
    return out


class ProcessVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` envs of a :data:`proxrl.fast_mujoco.TASKS` task in ``processes`` processes, this one
    included (module docstring); the outputs are those of ``MujocoVectorEnv(env_id, num_envs)``."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(self, env_id: str, num_envs: int, processes: int = 2, fallback: bool = True, **kwargs: Any) -> None:
        """``fallback``: when the workers are starved of CPU (the machine has no free core: waiting for
        them takes longer than stepping this process's slice, :data:`WATCH_STRIKES` windows of
        :data:`WATCH_STEPS` steps in a row), move every env into this process (:meth:`move_here`, the
        same outputs; a warning the first time), and give the workers their envs back
        (:meth:`move_back`) after :data:`RETRY_WINDOWS` windows, or more if they were starved again at
        once (see :data:`RETRY_MAX_WINDOWS`). ``moves_here`` and ``moves_back`` count the moves."""
        if not 2 <= processes <= num_envs:
            raise ValueError(f"processes must be in [2, num_envs={num_envs}], got {processes}")
        if os.name != "posix":
            raise OSError("env processes need a POSIX system (fds are passed to the workers)")
        bounds = np.linspace(0, num_envs, processes + 1).round().astype(int).tolist()
        self.local = MujocoVectorEnv(env_id, bounds[1], **kwargs)
        self.num_envs = num_envs
        self.single_observation_space = self.local.single_observation_space
        self.single_action_space = self.local.single_action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.spec = self.local.spec
        self.render_mode = None
        self.processes = processes
        obs_dim, act_dim = self.single_observation_space.shape[0], self.single_action_space.shape[0]
        self.workers: list[_Worker] = []
        try:
            for lo, hi in zip(bounds[1:-1], bounds[2:], strict=True):
                self.workers.append(_Worker(env_id, lo, hi, obs_dim, act_dim, kwargs))
            # not waited for here: the first request to a worker waits for it (_Worker.wait_ready)
        except BaseException:
            self.close()
            raise
        self._n0 = self._n_slice = bounds[1]
        self._env_id, self._kwargs = env_id, kwargs
        self._slice = self.local  # slice 0's envs; self.local is self._all while every env is here
        self._all: MujocoVectorEnv | None = None  # every env, made at the first move here
        self._idle: list[_Worker] = []  # the workers while their envs are stepped here
        self._watch = fallback
        self._local_s = self._wait_s = 0.0
        self._watched = self._strikes = 0
        self._retry = RETRY_WINDOWS  # windows all here before the next move back
        self._windows = 0  # windows since the last move (here or back)
        self.moves_here = self.moves_back = 0

    @property
    def moved_here(self) -> bool:
        """True once the workers' envs have been moved into this process (they may be back since)."""
        return self.moves_here > 0

    @property
    def envs(self) -> list[gym.Env]:
        """The envs of this process's slice (the first ones); the others live in the workers."""
        return self.local.envs

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Each env's own ``reset(seed=...)``; ``seed`` an int (env i gets seed + i) or one per env."""
        seeds = env_seeds(seed, self.num_envs)
        for w in self.workers:
            w.send(pickle.dumps(("reset", (seeds[w.lo : w.hi], options))))
        parts = _gather(self.workers, lambda: self.local.reset(seed=seeds[: self._n0], options=options)[0], "reply")
        return np.concatenate(parts), {}

    def step(self, actions: np.ndarray):
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions of shape {actions.shape}; expected {self.action_space.shape}")
        dtype = actions.dtype.str.encode()
        for w in self.workers:
            w.start_step(actions[w.lo : w.hi], dtype)
        done_here: list[float] = []

        def here() -> Any:
            out = self.local.step(actions[: self._n0])
            done_here.append(time.perf_counter())
            return out

        t0 = time.perf_counter()
        (obs0, rew0, term0, trunc0, info0), *_ = _gather(self.workers, here, "finish_step")
        t1 = time.perf_counter()
        vs = [w.v for w in self.workers]
        obs = np.concatenate([obs0, *(v["obs"] for v in vs)])
        reward = np.concatenate([rew0, *(v["reward"] for v in vs)])
        terminated = np.concatenate([term0, *(v["terminated"] for v in vs)])
        truncated = np.concatenate([trunc0, *(v["truncated"] for v in vs)])
        done = terminated | truncated
        info: dict[str, Any] = {}
        if done.any():
            final = np.zeros_like(obs)
            if "final_obs" in info0:
                final[: self._n0][info0["_final_obs"]] = info0["final_obs"][info0["_final_obs"]]
            for w, v in zip(self.workers, vs, strict=True):
                final[w.lo : w.hi][v["done"]] = v["final_obs"][v["done"]]
            info = {"final_obs": final, "_final_obs": done}
        if self._watch and self.workers:
            self._check_starved(done_here[0] - t0, t1 - done_here[0])
        elif self._idle:
            self._count_here()
        return obs, reward, terminated, truncated, info

    def _check_starved(self, local_s: float, wait_s: float) -> None:
        """Count one step's times (stepping here, then waiting for the workers) into the current window."""
        self._local_s += local_s
        self._wait_s += wait_s
        self._watched += 1
        if self._watched < WATCH_STEPS:
            return
        self._strikes = self._strikes + 1 if self._wait_s > self._local_s else 0
        local_ms, wait_ms = 1e3 * self._local_s / self._watched, 1e3 * self._wait_s / self._watched
        self._local_s = self._wait_s = 0.0
        self._watched = 0
        self._windows += 1
        if self._strikes < WATCH_STRIKES:
            return
        again_at_once = self.moves_back > 0 and self._windows <= RETRY_WINDOWS
        self._retry = min(2 * self._retry, RETRY_MAX_WINDOWS) if again_at_once else RETRY_WINDOWS
        if self.move_here() and self.moves_here == 1:
            warnings.warn(
                f"the env worker process got no core of its own (waiting for it took {wait_ms:.2f} ms per step, "
                f"stepping the envs here {local_ms:.2f} ms): all {self.num_envs} envs are stepped in this process "
                f"for now, and the worker gets its envs back after {self._retry * WATCH_STEPS} vector steps to try "
                "again (the same numbers either way; set env_processes=1 on a busy machine)",
                RuntimeWarning,
                stacklevel=3,
            )

    def _count_here(self) -> None:
        """Count one step with every env here; move the envs back to the workers when the wait is over."""
        self._watched += 1
        if self._watched >= WATCH_STEPS:
            self._watched = 0
            self._windows += 1
            if self._windows >= self._retry:
                self.move_back()

    def move_here(self) -> bool:
        """Move every worker's envs into this process (their states copied exactly: the outputs do not
        change); the workers wait, idle, for :meth:`move_back`. False, and nothing changed, when a state
        cannot be captured (the starved check is then off)."""
        from proxrl.envstate import set_env_states

        if not self.workers:
            return True
        states = self.get_env_states()
        if states is None:
            self._watch = False
            return False
        if self._all is None:
            self._all = MujocoVectorEnv(self._env_id, self.num_envs, **self._kwargs)
            self._all.reset(seed=list(range(self.num_envs)))  # Gymnasium steps only reset envs; states replace it
        set_env_states(self._all, states)
        self.local, self._idle, self.workers, self._n0 = self._all, self.workers, [], self.num_envs
        self.moves_here += 1
        self._restart_watch()
        return True

    def move_back(self) -> bool:
        """Give the idle workers their envs back (states copied exactly); False if they are not idle."""
        from proxrl.envstate import get_env_states, set_env_states

        if not self._idle or self._all is None:
            return False
        states = get_env_states(self._all)
        if states is None:  # cannot happen (they were captured for the move here); stay here if it does
            self._watch = False
            return False
        for w in self._idle:
            w.call("set_states", states[w.lo : w.hi])
        set_env_states(self._slice, states[: self._n_slice])
        self.local, self.workers, self._idle, self._n0 = self._slice, self._idle, [], self._n_slice
        self.moves_back += 1
        self._restart_watch()
        return True

    def _restart_watch(self) -> None:
        self._local_s = self._wait_s = 0.0
        self._watched = self._strikes = self._windows = 0

    def get_env_states(self) -> list[dict[str, Any]] | None:
        """:func:`proxrl.envstate.get_env_states` of every slice, in env order (``None`` if any is)."""
        from proxrl.envstate import get_env_states

        parts = [get_env_states(self.local), *(w.call("get_states") for w in self.workers)]
        return None if any(p is None for p in parts) else [s for p in parts for s in p]

    def set_env_states(self, states: list[dict[str, Any]]) -> None:
        """Restore states from :meth:`get_env_states`."""
        from proxrl.envstate import set_env_states

        if len(states) != self.num_envs:
            raise ValueError(f"{len(states)} env states for {self.num_envs} envs")
        set_env_states(self.local, states[: self._n0])
        for w in self.workers:
            w.call("set_states", states[w.lo : w.hi])

    def close(self, **kwargs: Any) -> None:
        for w in [*getattr(self, "workers", []), *getattr(self, "_idle", [])]:
            w.close()
        here = (getattr(self, k, None) for k in ("local", "_slice", "_all"))
        for envs in {id(e): e for e in here if e is not None}.values():
            envs.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # at interpreter shutdown modules may be gone
            self.close()


def _cores() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def auto_processes(envs: int) -> tuple[int, str]:
    """What ``env_processes="auto"`` means here for a run of ``envs`` envs that can be split (the
    gymnasium backend's question, :meth:`proxrl.env_backends.gymnasium.GymnasiumBackend.processes`):
    (processes, why).

    2 when there are at least 2 envs, on POSIX, and this process may use at least 2 cores; 1 otherwise,
    and inside ``proxrl reproduce`` / ``proxrl sweep`` (:data:`AUTO_ENV` set), which run one training per
    core already. The machine's load is not read: the choice depends on the config and the machine only,
    and any choice gives the same numbers."""
    forced = os.environ.get(AUTO_ENV, "").strip()
    if forced:
        if not forced.isdigit() or int(forced) < 1:
            raise ValueError(f"{AUTO_ENV}={forced!r}: must be a positive integer")
        n = int(forced)
        if n == 1:
            return 1, f"{AUTO_ENV}=1 (one run per core already)"
        why = f"{AUTO_ENV}={n}"
    else:
        n, why = 2, "a second core is available"
    if os.name != "posix":
        return 1, "not a POSIX system"
    if envs < 2:
        return 1, "a single env"
    if not forced and _cores() < 2:
        return 1, "this process may use 1 core"
    return min(n, envs), why
