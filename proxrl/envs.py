"""Vectorised Gymnasium environments, checks, and running normalisation statistics.

``make_vec_env(env_id, n, backend)`` gives the envs of an env backend (:mod:`proxrl.env_backends`:
gymnasium, whose MuJoCo tasks of :mod:`proxrl.fast_mujoco` are stepped by proxrl bit-identically to
Gymnasium's SyncVectorEnv; gymnasium-sync; envpool) behind one API, checked.

Environments autoreset in SAME_STEP mode: when an episode ends, ``step`` returns the first
observation of the next episode and the true final observation in ``info['final_obs']``, so a
time-limit truncation can be bootstrapped from the value of the real final state.

Observation normalisation and reward scaling use one set of running statistics for the whole
vector of envs (as SB3's VecNormalize), updated on the host with NumPy; their state is part of
the checkpoint.
"""

from __future__ import annotations

import types
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from proxrl.errors import ConfigError, ProxrlError, closest

__all__ = [
    "make_vec_env",
    "build_vec_env",
    "check_env_id",
    "check_spaces",
    "env_failure",
    "probe_env",
    "guard_envs",
    "CheckedEnv",
    "RunningMeanStd",
    "Normalizer",
    "EnvError",
]


class EnvError(ProxrlError, ValueError):
    """The environment produced or declared something proxrl cannot use."""


def check_spaces(env_id: str, obs_space: gym.Space, act_space: gym.Space) -> None:
    """Raise :class:`ConfigError` unless the observation is a flat Box and the action a finite Box or a Discrete."""
    if isinstance(act_space, gym.spaces.Discrete):
        if act_space.start != 0:
            raise ConfigError("env", env_id, f"has a Discrete action space starting at {act_space.start}; 0 is needed")
        check_obs_space(env_id, obs_space)
        return
    if not isinstance(act_space, gym.spaces.Box):
        raise ConfigError(
            "env", env_id, f"has action space {act_space}; only Box (Gaussian) and Discrete (Categorical) are supported"
        )
    if not (np.all(np.isfinite(act_space.low)) and np.all(np.isfinite(act_space.high))):
        raise ConfigError("env", env_id, f"has an unbounded action space {act_space}; its Box bounds must be finite")
    if len(act_space.shape) != 1:
        raise ConfigError("env", env_id, f"has action shape {act_space.shape}; only flat (1-D) actions are supported")
    check_obs_space(env_id, obs_space)


def check_obs_space(env_id: str, obs_space: gym.Space) -> None:
    """Raise :class:`ConfigError` unless the observation space is a flat numeric Box."""
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise ConfigError(
            "env", env_id, f"has observation space {obs_space}; only flat (1-D) Box observations are supported"
        )
    if not np.issubdtype(obs_space.dtype, np.floating) and not np.issubdtype(obs_space.dtype, np.integer):
        raise ConfigError("env", env_id, f"has observation dtype {obs_space.dtype}; a numeric dtype is needed")


def _entry_module(entry_point: Any) -> str:
    """The module of a Gymnasium entry point ("pkg.mod:Class" or a callable)."""
    if isinstance(entry_point, str):
        return entry_point.partition(":")[0]
    return getattr(entry_point, "__module__", "") or ""


def check_env_id(env_id: str) -> None:
    """Raise :class:`ConfigError` for an unregistered id, suggesting the closest registered one.

    A module-qualified id (``mymodule:MyEnv-v0``, Gymnasium's syntax) imports ``mymodule`` first."""
    from proxrl.plugins import env_module, import_problem

    module = env_module(env_id)
    if module is not None:
        before = set(gym.registry)
        problem = import_problem(module)
        if problem is not None:
            raise ConfigError("env", env_id, f"names the module {module!r}, which {problem}")
        name = env_id.partition(":")[2]
        if name not in gym.registry:
            own = [  # the ids this import added, and those whose entry point is in the module
                i
                for i, spec in gym.registry.items()
                if i not in before or _entry_module(spec.entry_point).split(".")[0] == module
            ]
            said = f"; it registered {', '.join(own)}{closest(name, own)}" if own else closest(name, list(gym.registry))
            raise ConfigError("env", env_id, f"importing {module} did not register {name!r}{said}")
        return
    if env_id not in gym.registry:
        raise ConfigError("env", env_id, f"is not a registered Gymnasium id{closest(env_id, list(gym.registry))}")


def make_vec_env(
    env_id: str,
    num_envs: int,
    backend: str = "gymnasium",
    processes: int = 1,
    env_kwargs: dict[str, Any] | None = None,
) -> gym.vector.VectorEnv:
    """``num_envs`` copies of ``env_id`` with SAME_STEP autoreset from the env backend ``backend``
    (:mod:`proxrl.env_backends`), after its checks: Gymnasium's envs in a
    :class:`proxrl.fast_mujoco.MujocoVectorEnv` (``backend="gymnasium"`` and a task it supports:
    bit-identical outputs, faster) or a Gymnasium SyncVectorEnv (any other id, or
    ``backend="gymnasium-sync"``); with ``backend="envpool"`` an
    :class:`proxrl.envpool_backend.EnvPoolVectorEnv`. ``processes`` > 1 splits the fast vector step
    over that many processes (:class:`proxrl.env_workers.ProcessVectorEnv`, same outputs; ignored when
    Gymnasium's SyncVectorEnv is used). ``env_kwargs`` go to the env's constructor (then Gymnasium's
    SyncVectorEnv is used: the fast vector step knows only the default envs)."""
    from proxrl.env_backends import env_backend

    b = env_backend(backend)
    if b.on_device:
        raise ConfigError("env_backend", backend, "steps its envs on the device (proxrl.ondevice), not as a vector env")
    env_kwargs = dict(env_kwargs or {})
    b.check(types.SimpleNamespace(env=env_id, env_kwargs=env_kwargs, num_envs=num_envs, num_seeds=1, env_processes=1))
    return build_vec_env(b, env_id, num_envs, processes, env_kwargs)


def build_vec_env(
    backend: Any, env_id: str, num_envs: int, processes: int = 1, env_kwargs: dict[str, Any] | None = None
) -> gym.vector.VectorEnv:
    """The envs of the resolved ``backend`` (an :class:`proxrl.env_backends.EnvBackend`; its config checks
    have run), probed: one reset and one step against the declared spaces (:func:`probe_env`), and
    each sub-env of a SyncVectorEnv guarded (:class:`CheckedEnv`). An error of the env's constructor is
    an :class:`EnvError` (a ``TypeError`` with ``env_kwargs``: a :class:`ConfigError` on them)."""
    env_kwargs = dict(env_kwargs or {})
    try:
        envs = backend.make(env_id, num_envs, processes, env_kwargs)
    except ProxrlError:
        raise
    except TypeError as e:
        if not env_kwargs:
            raise EnvError(env_failure(env_id, e, "could not be created")) from e
        raise ConfigError("env_kwargs", env_kwargs, f"were rejected by {env_id}'s constructor ({e})") from None
    except Exception as e:  # noqa: BLE001 - the env's constructor (or a missing optional dependency of it)
        kw = f" with env_kwargs {env_kwargs}" if env_kwargs else ""
        raise EnvError(env_failure(env_id, e, f"could not be created{kw}")) from e
    try:
        check_spaces(env_id, envs.single_observation_space, envs.single_action_space)
        probe_env(env_id, envs)
    except (ConfigError, EnvError) as e:
        envs.close()
        if isinstance(e, EnvError) and env_kwargs:  # the first reset or step, of an env made with these kwargs
            raise EnvError(f"{e} (the env was made with env_kwargs {env_kwargs})") from e
        raise
    if isinstance(envs, gym.vector.SyncVectorEnv):
        guard_envs(env_id, envs)
    return envs


def env_failure(env_id: str, error: BaseException, what: str) -> str:
    """One line for an exception raised inside the environment: ``environment ID <what>: Type: message``;
    a Gymnasium ``DependencyNotInstalled`` says that an optional dependency of the env is missing."""
    if isinstance(error, gym.error.DependencyNotInstalled):
        return f"environment {env_id} needs an optional dependency that is not installed: {error}"
    return f"environment {env_id} {what}: {type(error).__name__}: {error}"


def _describe(out: Any) -> str:
    """What an env's reset/step returned, in words: '4 values (ndarray, float, bool, dict)'."""
    if isinstance(out, tuple):
        return f"{len(out)} values ({', '.join(type(x).__name__ for x in out)})"
    return f"a {type(out).__name__}"


class CheckedEnv(gym.Wrapper):
    """Checks what the env it wraps returns at every reset and step, after the probe of
    :func:`probe_env`: Gymnasium's 2-tuple reset and 5-tuple step, observations of the declared shape.
    Anything else is an :class:`EnvError` naming the env id, its index in the vector, the step of its
    episode and what it returned, instead of an error from inside Gymnasium's vector env
    (``ValueError: Output array is the wrong shape``, ``not enough values to unpack``). It sits innermost,
    under Gymnasium's own wrappers (the time limit unpacks the step too)."""

    def __init__(self, env: gym.Env, env_id: str, index: int) -> None:
        super().__init__(env)
        self.env_id, self.index, self.steps = env_id, index, 0

    def _fail(self, what: str) -> EnvError:
        return EnvError(f"environment {self.env_id} (env {self.index}, step {self.steps} of its episode): {what}")

    def _check_obs(self, call: str, obs: Any) -> None:
        shape, declared = np.shape(obs), self.env.observation_space.shape
        if shape != declared:
            raise self._fail(
                f"{call} returned an observation of shape {shape}, but its observation space declares {declared}"
            )

    def reset(self, **kwargs: Any) -> Any:
        self.steps = 0
        out = self.env.reset(**kwargs)
        if not isinstance(out, tuple) or len(out) != 2:
            raise self._fail(f"reset returned {_describe(out)}; Gymnasium's API needs 2 (obs, info)")
        self._check_obs("reset", out[0])
        return out

    def step(self, action: Any) -> Any:
        self.steps += 1
        out = self.env.step(action)
        if not isinstance(out, tuple) or len(out) != 5:
            raise self._fail(
                f"step returned {_describe(out)}; Gymnasium's API needs 5 (obs, reward, terminated, truncated, info)"
                + (
                    ", and 4 is the old Gym API (obs, reward, done, info)"
                    if isinstance(out, tuple) and len(out) == 4
                    else ""
                )
            )
        self._check_obs("step", out[0])
        return out


def guard_envs(env_id: str, envs: gym.vector.SyncVectorEnv) -> None:
    """Put a :class:`CheckedEnv` innermost in each sub-env of ``envs`` (between the env and Gymnasium's
    wrappers)."""
    for i, env in enumerate(envs.envs):
        if not isinstance(env, gym.Wrapper):
            envs.envs[i] = CheckedEnv(env, env_id, i)
            continue
        w = env
        while isinstance(w.env, gym.Wrapper):
            w = w.env
        w.env = CheckedEnv(w.env, env_id, i)


def probe_env(env_id: str, envs: gym.vector.VectorEnv) -> None:
    """One reset and one random step, checked against the declared spaces: of the first sub-env of a
    SyncVectorEnv, or of the whole vector (its env 0) for a vector env without ``.envs`` such as
    EnvPool's (training resets again with its seed).

    Raises :class:`EnvError` naming the env and what is wrong, instead of an error from deep inside
    Gymnasium or a silent NaN run later.
    """
    sub = envs.envs[0] if hasattr(envs, "envs") else None
    env = sub if sub is not None else envs
    try:
        obs, _ = env.reset(seed=0)
        out = env.step(env.action_space.sample())
    except Exception as e:  # noqa: BLE001 - any failure here is the environment's
        raise EnvError(env_failure(env_id, e, "failed its first reset/step")) from e
    if not isinstance(out, tuple) or len(out) != 5:
        n = len(out) if isinstance(out, tuple) else type(out).__name__
        raise EnvError(f"environment {env_id}: step returned {n} values; Gymnasium's API needs 5")
    space, reward = envs.single_observation_space, np.asarray(out[1])
    if sub is not None:
        space = sub.observation_space
    else:  # a vector: check env 0's row
        n = envs.num_envs
        for what, o in (("reset", obs), ("step", out[0]), ("step reward", reward)):
            if np.shape(o)[:1] != (n,):
                raise EnvError(f"environment {env_id}: {what} returned a batch of shape {np.shape(o)}, not {n} envs")
        obs, out, reward = np.asarray(obs)[0], (np.asarray(out[0])[0], *out[1:]), reward[0]
    for what, o in (("reset", obs), ("step", out[0])):
        o = np.asarray(o)
        if o.shape != space.shape:
            raise EnvError(
                f"environment {env_id}: {what} returned observations of shape {o.shape}, "
                f"but its observation space declares {space.shape}"
            )
        if not np.issubdtype(o.dtype, np.number):
            raise EnvError(f"environment {env_id}: {what} returned observations of dtype {o.dtype}; numbers needed")
        if not np.isfinite(o).all():
            raise EnvError(f"environment {env_id}: {what} returned a non-finite observation (env 0, step 0)")
    if reward.shape != () or not np.issubdtype(reward.dtype, np.number):
        raise EnvError(f"environment {env_id}: step returned reward {out[1]!r}; a number is needed")
    if not np.isfinite(reward):
        raise EnvError(f"environment {env_id}: step returned a non-finite reward {out[1]}")


def _mean_var(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """``(x.mean(axis=0), x.var(axis=0), len(x))`` with NumPy's own operations in NumPy's order (so the
    same bits), without the Python overhead of ``np.mean`` / ``np.var`` (they ran once per env step)."""
    if x.dtype.kind not in "fc":
        x = x.astype(np.float64)  # as np.mean / np.var do for integers and booleans
    n = x.shape[0]
    mean = np.add.reduce(x, axis=0) / n
    d = x - mean
    return mean, np.add.reduce(np.multiply(d, d, out=d), axis=0) / n, n


def normalizer_settings(cfg: Any) -> dict[str, Any]:
    """The normaliser's settings in a :class:`~proxrl.config.TrainConfig` (for :class:`Normalizer` and
    :class:`proxrl.ondevice.JaxNormalizer`)."""
    return {
        "num_envs": cfg.num_envs,
        "gamma": cfg.onpolicy.gamma,
        "clip_obs": cfg.clip_obs,
        "clip_reward": cfg.clip_reward,
        "normalize_obs": cfg.normalize_obs,
        "normalize_reward": cfg.normalize_reward,
    }


def merge_moments(mean: Any, var: Any, count: Any, b_mean: Any, b_var: Any, b_count: Any) -> tuple[Any, Any, Any]:
    """Chan et al.'s parallel update of (mean, var, count) with a batch's (mean, var, count), in any
    array library (NumPy on the host, float64; JAX on the device, float32: :mod:`proxrl.ondevice`):

    delta = b_mean - mean, n = count + b_count, mean' = mean + delta b_count / n,
    var' = (var count + b_var b_count + delta^2 count b_count / n) / n.
    """
    delta = b_mean - mean
    tot = count + b_count
    new_mean = mean + delta * b_count / tot
    m2 = var * count + b_var * b_count + delta**2 * count * b_count / tot
    return new_mean, m2 / tot, tot


def scale_obs(xp: Any, obs: Any, mean: Any, var: Any, epsilon: float, clip: float) -> Any:
    """clip((obs - mean) / sqrt(var + eps), -clip, clip) with the array module ``xp`` (numpy or jax.numpy)."""
    return xp.clip((obs - mean) / xp.sqrt(var + epsilon), -clip, clip)


def scale_reward(xp: Any, reward: Any, return_var: Any, epsilon: float, clip: float) -> Any:
    """clip(r / sqrt(Var[R] + eps), -clip, clip) with the array module ``xp``."""
    return xp.clip(reward / xp.sqrt(return_var + epsilon), -clip, clip)


@dataclass
class RunningMeanStd:
    """Running mean and variance (Chan et al. parallel update), float64."""

    shape: tuple[int, ...] = ()
    mean: np.ndarray = field(default=None)  # type: ignore[assignment]
    var: np.ndarray = field(default=None)  # type: ignore[assignment]
    count: float = 1e-4

    def __post_init__(self) -> None:
        if self.mean is None:
            self.mean = np.zeros(self.shape, np.float64)
        if self.var is None:
            self.var = np.ones(self.shape, np.float64)

    def update(self, x: np.ndarray) -> None:
        """Merge the batch ``x`` (first axis = samples)."""
        self.mean, self.var, self.count = merge_moments(self.mean, self.var, self.count, *_mean_var(x))


@dataclass
class Normalizer:
    """Observation normalisation and reward scaling by the running std of the discounted return."""

    obs_dim: int
    num_envs: int
    gamma: float
    clip_obs: float = 10.0
    clip_reward: float = 10.0
    normalize_obs: bool = True
    normalize_reward: bool = True
    epsilon: float = 1e-8
    obs_rms: RunningMeanStd = field(init=False)
    ret_rms: RunningMeanStd = field(init=False)
    returns: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.obs_rms = RunningMeanStd((self.obs_dim,))
        self.ret_rms = RunningMeanStd(())
        self.returns = np.zeros(self.num_envs, np.float64)

    def obs(self, obs: np.ndarray, update: bool = True) -> np.ndarray:
        """(obs - mean) / sqrt(var + eps), clipped; updates the statistics first when ``update``."""
        if not self.normalize_obs:
            return obs.astype(np.float32)
        if update:
            self.obs_rms.update(obs)
        return self.apply_obs(obs)

    def apply_obs(self, obs: np.ndarray) -> np.ndarray:
        """Normalise with the current statistics, no update."""
        if not self.normalize_obs:
            return obs.astype(np.float32)
        z = scale_obs(np, obs, self.obs_rms.mean, self.obs_rms.var, self.epsilon, self.clip_obs)
        return z.astype(np.float32)

    def reward(self, reward: np.ndarray, done: np.ndarray) -> np.ndarray:
        """R <- gamma R + r; r / sqrt(Var[R] + eps), clipped; R <- 0 where the episode ended."""
        if not self.normalize_reward:
            return reward.astype(np.float32)
        self.returns = self.returns * self.gamma + reward
        self.ret_rms.update(self.returns)
        scaled = scale_reward(np, reward, self.ret_rms.var, self.epsilon, self.clip_reward)
        self.returns[done] = 0.0
        return scaled.astype(np.float32)

    def state_dict(self) -> dict[str, np.ndarray]:
        return {
            "obs_mean": self.obs_rms.mean,
            "obs_var": self.obs_rms.var,
            "obs_count": np.asarray(self.obs_rms.count),
            "ret_mean": np.asarray(self.ret_rms.mean),
            "ret_var": np.asarray(self.ret_rms.var),
            "ret_count": np.asarray(self.ret_rms.count),
            "returns": self.returns,
        }

    def load_state_dict(self, d: dict[str, np.ndarray]) -> None:
        self.obs_rms.mean = np.array(d["obs_mean"], np.float64)
        self.obs_rms.var = np.array(d["obs_var"], np.float64)
        self.obs_rms.count = float(d["obs_count"])
        self.ret_rms.mean = np.array(d["ret_mean"], np.float64)
        self.ret_rms.var = np.array(d["ret_var"], np.float64)
        self.ret_rms.count = float(d["ret_count"])
        returns = np.array(d["returns"], np.float64)
        if returns.shape == self.returns.shape:
            self.returns = returns
