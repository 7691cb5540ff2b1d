"""Configuration dataclasses and their validation.

Every field has a one-line docstring (it becomes ``proxrl train --help``). Validation runs at
construction of a run, before any compile or env step, and raises :class:`ConfigError` whose
message names the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import typing
import warnings
from dataclasses import dataclass, field
from typing import Any, Literal

from proxrl.env_backends import env_backend
from proxrl.errors import ConfigError, closest
from proxrl.plugins import NETWORKS, EnvKwargs, Imports, import_modules

__all__ = [
    "A2CConfig",
    "ConfigError",
    "ConstraintConfig",
    "ExactConfig",
    "OnPolicyConfig",
    "PolicyConfig",
    "PPOConfig",
    "TrainConfig",
    "check_constraint_fields",
    "check_int32_counts",
    "check_memory",
    "check_numbers",
    "closest",
    "likely_causes",
    "machine_memory",
    "memory_estimate",
    "validate",
]

INT32_MAX = 2**31 - 1
"""The largest integer setting: JAX computes with int32 (array sizes, scan lengths, optax's step count)."""
INT64_MAX = 2**63 - 1
"""The largest ``total_steps`` (a Python count of env steps; its gradient steps must still fit int32)."""
FLOAT32_MAX = 3.4028234663852886e38
"""The largest float32: float settings beyond it are refused (most are used as float32 on the device)."""
WIDE_INTS = ("total_steps",)
"""Integer fields whose bound is :data:`INT64_MAX` instead of :data:`INT32_MAX`."""


@dataclass
class PolicyConfig:
    """Actor and critic networks."""

    hidden_sizes: tuple[int, ...] = (64, 64)
    """Hidden layer widths of both the actor and the critic MLP (each >= 1; the networks, the batch's
    activations and the rollout must fit the machine's memory, estimated before anything is compiled)."""
    activation: Literal["tanh", "relu"] = "tanh"
    """Hidden activation."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the Gaussian policy, in [-20, 20] (std 2e-9 to 5e8 of the
    action's units; the action space is a bounded Box)."""
    state_dependent_std: bool = False
    """If true the log-std is a head of the actor MLP; otherwise a state-independent parameter."""
    network: str = "mlp"
    """mlp: the actor and critic MLPs above; another name: a network registered with
    proxrl.nets.register_network (your own Flax modules; --import the module that registers it)."""


@dataclass
class OnPolicyConfig:
    """What every on-policy algorithm of proxrl reads: rollout, returns, loss weights, optimizer."""

    learning_rate: float = 3e-4
    """Adam (or SGD) step size, > 0 (a float32)."""
    anneal_lr: bool = True
    """Anneal the learning rate linearly to 0 over training."""
    num_steps: int = 256
    """Steps per environment per rollout, >= 1; batch = num_envs * num_steps."""
    gamma: float = 0.99
    """Discount factor, in [0, 1]."""
    gae_lambda: float = 0.95
    """GAE lambda, in [0, 1]."""
    vf_coef: float = 0.5
    """Value loss coefficient, >= 0 (a float32)."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient, any float32 (negative: an entropy penalty; 0 in the paper's PPO; the bonus
    is a baseline the paper compares against)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip, > 0 (a float32; a huge value clips nothing)."""
    norm_adv: bool = True
    """Normalise advantages per minibatch."""
    optimizer: Literal["adam", "sgd", "rmsprop"] = "adam"
    """Optimizer (rmsprop: decay 0.99, as A2C). SGD makes the exact update reduce to eq. (2) of the paper."""
    adam_eps: float = 1e-5
    """Adam (and RMSprop) epsilon, in (0, 1] (above 1 it no longer guards a division, it rescales the step)."""

    def passes(self) -> tuple[int, int]:
        """(epochs, minibatches) per rollout: one full-batch step unless an algorithm says otherwise."""
        return (1, 1)

    def check(self, name: str, num_envs: int) -> None:
        """ConfigError for a setting of this algorithm's own (the shared ones are checked by :func:`validate`);
        ``name`` is the section's (``ppo``), the batch is ``num_envs * num_steps``."""


@dataclass
class PPOConfig(OnPolicyConfig):
    """PPO's hyperparameters (``--ppo.*``; defaults: openai/baselines PPO for MuJoCo)."""

    num_epochs: int = 10
    """Passes over each rollout batch, >= 1 (all of training's num_epochs * num_minibatches gradient steps
    must fit an int32: optax counts them)."""
    num_minibatches: int = 32
    """Minibatches per epoch, >= 1; must divide the batch."""
    clip_coef: float = 0.2
    """PPO surrogate clipping epsilon, in (0, 1] (the ratio is clipped to [1 - eps, 1 + eps]; also the value
    clip with clip_vloss)."""
    clip_vloss: bool = True
    """Clip the value loss around the old values (baselines does)."""

    def passes(self) -> tuple[int, int]:
        return (self.num_epochs, self.num_minibatches)

    def check(self, name: str, num_envs: int) -> None:
        batch_size = num_envs * self.num_steps
        _positive(f"{name}.num_epochs", self.num_epochs, integer=True)
        _positive(f"{name}.num_minibatches", self.num_minibatches, integer=True)
        if batch_size % self.num_minibatches != 0:
            raise ConfigError(
                f"{name}.num_minibatches",
                self.num_minibatches,
                f"must divide the batch num_envs*num_steps = {num_envs}*{self.num_steps} = {batch_size}",
            )
        if batch_size // self.num_minibatches < 2:
            raise ConfigError(f"{name}.num_minibatches", self.num_minibatches, "minibatches need at least 2 samples")
        _in_range(f"{name}.clip_coef", self.clip_coef, 0.0, 1.0, lo_open=True)


@dataclass
class A2CConfig(OnPolicyConfig):
    """A2C's hyperparameters (``--a2c.*``): one full-batch step per rollout. The defaults are the
    shared on-policy ones (SB3's A2C uses learning_rate 7e-4, rmsprop, num_steps 5, gae_lambda 1,
    norm_adv false: see experiments/a2c_hopper.toml)."""


SETTINGS: dict[str, type[OnPolicyConfig]] = {"ppo": PPOConfig, "a2c": A2CConfig}
"""The algorithms whose settings have a section of their own in :class:`TrainConfig` (``--ppo.*``,
``--a2c.*``, the keys of ``config.json``). The algorithms themselves are ``registry("algorithm")``
entries (:mod:`proxrl.algos`); one without a section here reads its settings from
``TrainConfig.algo_params``, so adding an algorithm touches no file of the config."""


def algorithm_names() -> list[str]:
    """Every ``algo`` name: each registered algorithm and each one with a settings section, and its
    ``pc-`` form (the algorithm with the proximity constraint(s))."""
    from proxrl.registry import registry

    bases = list(SETTINGS) + [n for n in registry("algorithm") if n not in SETTINGS]
    return [n for base in bases for n in (base, f"pc-{base}")]


def base_algorithm(algo: str) -> str:
    """'pc-ppo' -> 'ppo': the algorithm without the proximity constraint."""
    return algo.removeprefix("pc-")


@dataclass
class ExactConfig:
    """Inner loop of the exact update (Algorithm 1)."""

    noise: float = 0.0
    """Std of the Gaussian noise added to theta_t before the inner loop (Algorithm 1's 'Noise'), >= 0."""
    max_steps: int = 20
    """Cap on inner-loop iterations, >= 1."""
    tol: float = 1e-7
    """Stop when the global L2 norm of the inner-loop change is below this, > 0."""
    step_size: float = 1.0
    """Inner-loop step (in the optimizer's preconditioned metric), in [1e-6, 1]; 1.0 is a fixed-point iteration."""
    fallback_steps: int = 100
    """Cap on the L-BFGS steps that take over when a fixed-point step's residual grows, >= 0 (0: none)."""


UPDATES = ("fast", "exact")


@dataclass
class ConstraintConfig:
    """One proximity constraint k * d(f(anchor), f(theta)) and how it is optimised.

    Each part is ``{name, params}``: a name registered in :mod:`proxrl.registry` (a plugin module loaded
    with ``--import`` registers more) and its parameters. A parameter ``p`` of the entry ``name`` is read
    from ``<part>_params[p]``, else from the field ``<name>_<p>`` (``huber_delta``), else from the field
    ``p`` (``decay``, ``k``, ``k_decay``, ``k_final``, ``target``), else its default
    (:mod:`proxrl.formulas.settings`, the one mapping for the trainer, PCPPO and sweeps)."""

    statistic: str = "entropy"
    """Proximity statistic f: entropy | mean_action | log_std | std | distribution | value | value_variance |
    marginal_action_entropy, or a registered name."""
    distance: str = "squared"
    """Distance d: squared | absolute | huber | inverse_huber | kl, or a registered name."""
    anchor: str = "ema"
    """Anchor theta-tilde: ema (EMA of parameters) | previous (previous iterate) | ema_statistic (debiased EMA
    of f) | initial (theta_0, never moved), or a registered name."""
    decay: float = 0.99
    """EMA decay of the anchor, in [0, 1). Decay 0 equals 'previous'."""
    anchor_every: Literal["step", "iteration"] = "step"
    """Update the anchor after every gradient step or once per rollout iteration."""
    k: float = 0.01
    """Magnitude k of the proximity constraint, >= 0 (paper: 0.01)."""
    magnitude: str = "constant"
    """Schedule of k: constant | exponential | linear | adaptive, or a registered name."""
    k_decay: float = 0.999
    """Per-iteration factor of the exponential schedule, in [0, 1]."""
    k_final: float = 0.0
    """Final k of the linear schedule (reached at the end of training), >= 0."""
    target: float = 0.01
    """Target distance of the adaptive schedule, > 0 (k doubles above 1.5x target, halves below target/1.5)."""
    huber_delta: float = 1.0
    """Delta of the Huber distance, > 0."""
    statistic_params: EnvKwargs = field(default_factory=dict)
    """Parameters of the statistic (KEY=VALUE pairs), e.g. a plugin's."""
    distance_params: EnvKwargs = field(default_factory=dict)
    """Parameters of the distance (KEY=VALUE pairs), e.g. a plugin's; delta=2 equals --proximity.huber-delta 2."""
    anchor_params: EnvKwargs = field(default_factory=dict)
    """Parameters of the anchor (KEY=VALUE pairs), e.g. a plugin's; decay=0.9 equals --proximity.decay 0.9."""
    magnitude_params: EnvKwargs = field(default_factory=dict)
    """Parameters of the magnitude (KEY=VALUE pairs), e.g. a plugin's; k_final=0.1 equals --proximity.k-final 0.1."""


@dataclass
class TrainConfig:
    """A training run (proxrl train)."""

    env: str = "Hopper-v5"
    """Gymnasium environment id with a Box (Gaussian policy) or Discrete (Categorical) action space, e.g.
    Hopper-v5 or CartPole-v1; mymodule:MyEnv-v0 imports mymodule first (Gymnasium's module-qualified id)."""
    env_kwargs: EnvKwargs = field(default_factory=dict)
    """Keyword arguments of the environment's constructor (gymnasium.make(env, **env_kwargs)); on the
    command line KEY=VALUE pairs, each VALUE read as JSON when it parses (5, 0.1, true, [1, 2]) else a string."""
    imports: Imports = ()
    """Python modules imported before the config is validated (they register envs, statistics or
    distances); saved with the run, so resume, eval and proxrl.load import them too."""
    algo: str = "pc-ppo"
    """ppo / a2c (or a registered algorithm, proxrl.algos): the plain algorithm; pc-ppo / pc-a2c: with the
    proximity constraint(s) below. PPO reads --ppo.*, A2C (one full-batch step per rollout) --a2c.*, an
    algorithm without a section of its own --algo-params."""
    algo_params: EnvKwargs = field(default_factory=dict)
    """Settings of a registered algorithm that has no section of its own here (a plugin's: KEY=VALUE
    pairs, parsed by its registry entry); empty for ppo and a2c, which read --ppo.* and --a2c.*."""
    seed: int = 0
    """Random seed (network init, sampling, env resets), in [0, 2**31)."""
    num_seeds: int = 1
    """Train seeds seed, seed+1, ..., seed+num_seeds-1 (>= 1) together in one process: one vmapped update and one
    policy call per vector step for all of them, num_seeds * num_envs envs; each seed writes its own run
    directory run_dir/seed<s> (and run_dir/group.json describes the group)."""
    total_steps: int = 1_000_000
    """Total environment steps, at least one batch (below 2**63; training's gradient steps must fit an int32)."""
    num_envs: int = 8
    """Number of vectorised environments, >= 1."""
    env_backend: str = "gymnasium"
    """A registered env backend (proxrl.env_backends; a plugin module's with --import). gymnasium:
    Gymnasium's envs (gymnasium.make(env)); Hopper-v5, Walker2d-v5, HalfCheetah-v5 and Ant-v5 stepped
    together by proxrl.fast_mujoco (bit-identical to SyncVectorEnv, 1.2-1.5x faster), the others in
    Gymnasium's SyncVectorEnv; gymnasium-sync: always SyncVectorEnv (the reference); envpool: EnvPool's
    C++ vector env (pip install 'proxrl[envpool]'; its own MuJoCo build, see docs/envpool.md); jax: fully
    on the device (CPU or GPU), the env's JAX port (Hopper-v5 on MuJoCo MJX, pip install 'proxrl[mjx]'),
    rollout and update in compiled calls of device_iterations iterations (docs/gpu.md)."""
    device_iterations: int = 1
    """With env_backend jax: iterations (rollout + update) per compiled call (a lax.scan), >= 1; checkpoints
    and Ctrl-C take effect at the end of a call."""
    env_processes: int | Literal["auto"] = "auto"
    """Processes that step the envs, this one included (proxrl.env_workers: the envs are cut into this
    many slices, each stepped on its own core), only with env_backend gymnasium on the tasks
    proxrl.fast_mujoco steps. auto: 2 for a run that can use them and has a second core, 1 inside
    proxrl reproduce / sweep (one run per core already) and otherwise; the run's config.json records
    the value used. The outputs are the same for every value, only the speed changes (docs/performance.md)."""
    run_dir: str | None = None
    """Run directory (config, metrics, TensorBoard, checkpoints). The command line's default is
    runs/ALGO-ENV-sSEED-TIME (--no-save writes nothing); in the Python API None writes nothing to disk."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyperparameters (algo ppo / pc-ppo)."""
    a2c: A2CConfig = field(default_factory=A2CConfig)
    """A2C hyperparameters (algo a2c / pc-a2c)."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """Networks."""
    proximity: ConstraintConfig = field(default_factory=ConstraintConfig)
    """The proximity constraint used by pc-ppo."""
    extra_constraints: tuple[ConstraintConfig, ...] = ()
    """Further constraints combined with the first (Python API)."""
    update: Literal["fast", "exact"] = "fast"
    """How the constraints are optimised: fast = Algorithm 2 (the penalty added to the loss); exact =
    Algorithm 1 (the optimizer's step, then the proximal map of the penalty)."""
    exact: ExactConfig = field(default_factory=ExactConfig)
    """Inner loop of the exact update."""
    normalize_obs: bool = True
    """Normalise observations with running statistics shared across the vector of envs."""
    normalize_reward: bool = True
    """Scale rewards by the running std of the discounted return."""
    clip_obs: float = 10.0
    """Clip normalised observations to [-clip_obs, clip_obs], > 0 (a float32)."""
    clip_reward: float = 10.0
    """Clip scaled rewards to [-clip_reward, clip_reward], > 0 (a float32)."""
    checkpoint_every: int = 50
    """Write a checkpoint every N iterations (and at the end, and on SIGINT/SIGTERM), >= 0; 0: not by count."""
    checkpoint_seconds: float = 120.0
    """Also write a checkpoint whenever this many seconds of wall time have passed since the last one, so
    that a killed run loses at most that much work however long its iterations, >= 0; 0: not by time."""
    keep_checkpoints: int = 3
    """Number of most recent checkpoints kept, >= 1."""
    nonfinite: Literal["stop", "skip"] = "stop"
    """A non-finite loss or gradient: stop (ModelError; the last checkpoint is the last good state) or
    skip that update and count it (losses/nonfinite is the fraction skipped). It covers the model's values
    only. A NaN/inf observation or reward from the environment always stops the run (EnvError, naming the
    env and the step), because once let through it would enter the running normaliser's statistics (making
    every later observation NaN) and the episode's return, which skipping an update cannot undo."""
    tensorboard: bool = True
    """Write TensorBoard event files."""
    progress: bool = True
    """Show a progress bar."""

    @property
    def onpolicy(self) -> OnPolicyConfig:
        """The hyperparameters of ``algo``: the field of its name (``ppo`` for PPO and PC-PPO, ...), or
        ``algo_params`` parsed by the algorithm's registry entry for one without a field."""
        name = base_algorithm(self.algo)
        if name in SETTINGS:
            return getattr(self, name)
        from proxrl.registry import registry

        return registry("algorithm").lookup(name, "algo").parse(self.algo_params, where="algo_params")

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.onpolicy.num_steps

    @property
    def schedule(self) -> tuple[int, int]:
        """(epochs, minibatches) per rollout of the algorithm."""
        return self.onpolicy.passes()

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.schedule[1]

    @property
    def num_iterations(self) -> int:
        return max(1, self.total_steps // self.batch_size)

    def constraints(self) -> tuple[ConstraintConfig, ...]:
        """The active proximity constraints (none for plain PPO)."""
        if not self.algo.startswith("pc-"):
            return ()
        return (self.proximity, *self.extra_constraints)


@functools.cache
def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _number_kind(hint: Any) -> type | None:
    """``int``, ``float`` or ``bool`` for a field of that type (also ``int | Literal[...]`` and
    ``tuple[int, ...]``, whose elements are checked), else None."""
    if hint in (int, float, bool):
        return hint
    args = typing.get_args(hint)
    if typing.get_origin(hint) is tuple and args and args[0] in (int, float):
        return args[0]
    return int if int in args else None


def _check_number(name: str, value: Any, kind: type, floats: bool = True) -> None:
    """ConfigError unless ``value`` is a ``kind`` that JAX holds: an int within int32 (int64 for
    :data:`WIDE_INTS`), a float finite within float32 (``floats=False``: a float's type only), a bool a bool."""
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(name, value, "must be true or false")
    elif kind is int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(name, value, "must be an integer")
        top, what = (INT64_MAX, "int64") if name in WIDE_INTS else (INT32_MAX, "JAX's int32")
        if not -top - 1 <= value <= top:
            raise ConfigError(name, value, f"must be an integer in [{-top - 1:,}, {top:,}] ({what})")
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(name, value, "must be a number")
    elif floats and not -FLOAT32_MAX <= value <= FLOAT32_MAX:  # also False for NaN
        raise ConfigError(name, value, f"must be a finite number of at most {FLOAT32_MAX:.4g} in magnitude (float32)")


def check_numbers(obj: Any, prefix: str = "", floats: bool = True) -> None:
    """Check the type and size of every numeric and boolean field of the config dataclass ``obj`` and of
    the sections it holds, used by the run or not (:func:`_check_number`; ``floats=False``: not yet the floats' sizes);
    each field's own range is checked by :func:`validate`, between the two."""
    for f in dataclasses.fields(obj):
        name, value, hint = prefix + f.name, getattr(obj, f.name), _field_types(type(obj))[f.name]
        if dataclasses.is_dataclass(value):
            check_numbers(value, f"{name}.", floats)
            continue
        if isinstance(value, tuple) and value and all(dataclasses.is_dataclass(v) for v in value):
            for i, v in enumerate(value):
                check_numbers(v, f"{name}[{i}].", floats)
            continue
        kind = _number_kind(hint)
        if kind is None:
            continue
        if typing.get_origin(hint) is tuple:
            if not isinstance(value, (tuple, list)):
                raise ConfigError(name, value, f"must be a tuple of {kind.__name__}s")
            for v in value:
                _check_number(name, v, kind, floats)
        elif hint is kind or (isinstance(value, int) and not isinstance(value, bool)):
            _check_number(name, value, kind, floats)  # of a union (env_processes) only the int's size


def _positive(name: str, value: float, integer: bool = False) -> None:
    if integer:
        if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise ConfigError(name, value, "must be a positive integer")
        return
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ConfigError(name, value, "must be a finite number > 0")


def _in_range(name: str, value: float, lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (lo < value if lo_open else lo <= value) and (value < hi if hi_open else value <= hi)
    if not ok:
        raise ConfigError(name, value, f"must be in {'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}")


def _choice(name: str, value: str, options: tuple[str, ...] | list[str]) -> None:
    if value not in options:
        raise ConfigError(name, value, f"must be one of {', '.join(options)}{closest(str(value), options)}")


def validate_constraint(
    c: ConstraintConfig, prefix: str = "proximity", update: str = "fast", num_updates: int = 1
) -> Any:
    """Check one active constraint's fields (:func:`check_constraint_fields`) and warn when, with
    ``update`` (the run's), it has no effect; combinations needing the policy are checked when the
    learner is built (:func:`proxrl.learner.build_constraints`). Returns the resolved constraint."""
    resolved = check_constraint_fields(c, prefix, num_updates)
    if resolved.follows_params and update == "fast" and c.anchor_every == "step" and not resolved.inactive:
        warnings.warn(
            f"{prefix}: with the fast update, an anchor moved to the current parameters at every step "
            f"(anchor={c.anchor!r}, decay={c.decay}, anchor_every='step') makes the penalty's gradient zero: "
            "the constraint has no effect. Use anchor_every='iteration', an EMA decay > 0, or update='exact'.",
            stacklevel=3,
        )
    return resolved


def check_constraint_fields(c: ConstraintConfig, prefix: str = "proximity", num_updates: int = 1) -> Any:
    """ConfigError for a field of the constraint ``c`` (named ``prefix``) outside its range, a name not in
    the registry, a parameter its entry does not take, or a statistic, distance and anchor that do not go
    together; checked for plain PPO / A2C too. Returns the resolved constraint
    (:func:`proxrl.formulas.settings.resolve`; ``num_updates``: the run's k-updates, a schedule's length)."""
    from proxrl.formulas.settings import resolve

    _choice(f"{prefix}.anchor_every", c.anchor_every, ("step", "iteration"))
    _in_range(f"{prefix}.decay", c.decay, 0.0, 1.0, hi_open=True)
    _in_range(f"{prefix}.k", c.k, 0.0, math.inf, hi_open=True)
    _in_range(f"{prefix}.k_decay", c.k_decay, 0.0, 1.0)
    _in_range(f"{prefix}.k_final", c.k_final, 0.0, math.inf, hi_open=True)
    _positive(f"{prefix}.target", c.target)
    _positive(f"{prefix}.huber_delta", c.huber_delta)
    return resolve(c, num_updates=num_updates, prefix=prefix)


def _check_env_processes(cfg: TrainConfig) -> None:
    """'auto' or a positive integer (what the backend can do with it: its ``check``)."""
    v = cfg.env_processes
    if v != "auto" and (not isinstance(v, int) or isinstance(v, bool) or v <= 0):
        raise ConfigError("env_processes", v, "must be 'auto' or a positive integer (1 steps the envs in this process)")


def validate(cfg: TrainConfig) -> None:
    """Validate a :class:`TrainConfig`; raise :class:`ConfigError` on the first bad field.

    Every field is checked, also those of the sections the run does not use (the proximity constraint of
    plain PPO, A2C's settings of a PPO run), and nothing is built or compiled: the modules of
    ``cfg.imports`` are imported first (they may register the statistics, distances or envs that the
    config names), a Gymnasium env id is looked up in Gymnasium's registry (importing the module of a
    ``module:Id``), and the sizes are checked against int32 and the machine's memory
    (:func:`memory_estimate`)."""
    if isinstance(cfg.imports, str) or not all(isinstance(m, str) and m for m in cfg.imports):
        raise ConfigError("imports", cfg.imports, "must be a tuple of module names")
    import_modules(cfg.imports)
    if not isinstance(cfg.env, str) or not cfg.env:
        raise ConfigError("env", cfg.env, "must be a registered Gymnasium id such as 'Hopper-v5'")
    check_numbers(cfg, floats=False)  # types and int sizes first; a float's own range (below) says most
    if not isinstance(cfg.env_kwargs, dict) or not all(isinstance(k, str) for k in cfg.env_kwargs):
        raise ConfigError("env_kwargs", cfg.env_kwargs, "must be a dict of keyword arguments (str keys)")
    _choice("algo", cfg.algo, algorithm_names())
    backend = env_backend(cfg.env_backend)
    _positive("device_iterations", cfg.device_iterations, integer=True)
    if not isinstance(cfg.seed, int) or isinstance(cfg.seed, bool) or not 0 <= cfg.seed < 2**31:
        raise ConfigError("seed", cfg.seed, "must be an integer in [0, 2**31)")
    _positive("num_envs", cfg.num_envs, integer=True)
    _positive("num_seeds", cfg.num_seeds, integer=True)
    _check_env_processes(cfg)
    if cfg.seed + cfg.num_seeds > 2**31:
        raise ConfigError("num_seeds", cfg.num_seeds, f"seed + num_seeds must stay below 2**31 (seed is {cfg.seed})")
    _positive("total_steps", cfg.total_steps, integer=True)
    _check_algorithm_settings(cfg)
    if not cfg.policy.hidden_sizes:
        raise ConfigError("policy.hidden_sizes", cfg.policy.hidden_sizes, "needs at least one layer")
    for w in cfg.policy.hidden_sizes:
        _positive("policy.hidden_sizes", w, integer=True)
    _choice("policy.activation", cfg.policy.activation, ("tanh", "relu"))
    _choice("policy.network", cfg.policy.network, ["mlp", *sorted(NETWORKS)])
    _in_range("policy.log_std_init", cfg.policy.log_std_init, -20.0, 20.0)
    _positive("clip_obs", cfg.clip_obs)
    _positive("clip_reward", cfg.clip_reward)
    if not isinstance(cfg.checkpoint_every, int) or cfg.checkpoint_every < 0:
        raise ConfigError("checkpoint_every", cfg.checkpoint_every, "must be an integer >= 0")
    if (
        isinstance(cfg.checkpoint_seconds, bool)
        or not isinstance(cfg.checkpoint_seconds, int | float)
        or not math.isfinite(cfg.checkpoint_seconds)
        or cfg.checkpoint_seconds < 0
    ):
        raise ConfigError("checkpoint_seconds", cfg.checkpoint_seconds, "must be a finite number of seconds >= 0")
    _positive("keep_checkpoints", cfg.keep_checkpoints, integer=True)
    _choice("nonfinite", cfg.nonfinite, ("stop", "skip"))
    _choice("update", cfg.update, UPDATES)
    _check_exact(cfg.exact)
    active = bool(cfg.constraints())
    for i, c in enumerate((cfg.proximity, *cfg.extra_constraints)):
        prefix = "proximity" if i == 0 else f"extra_constraints[{i - 1}]"
        if active:
            validate_constraint(c, prefix, cfg.update)
        else:
            check_constraint_fields(c, prefix)
    check_numbers(cfg)  # then what no range covers: float32 sizes, NaN and inf
    check_int32_counts(cfg)
    check_memory(cfg)
    backend.check(cfg)  # last: it may import the module of a module:Id


def check_int32_counts(cfg: TrainConfig) -> None:
    """ConfigError when a count of the jitted update overflows an int32: the samples of a rollout (all
    seeds) or training's gradient steps (optax counts them, and the learning rate is annealed by the count)."""
    name = base_algorithm(cfg.algo)
    samples = cfg.batch_size * cfg.num_seeds
    if samples > INT32_MAX:
        raise ConfigError(
            f"{name}.num_steps",
            cfg.onpolicy.num_steps,
            f"num_seeds * num_envs * num_steps = {samples:,} samples per rollout must fit an int32 ({INT32_MAX:,})",
        )
    epochs, minibatches = cfg.schedule
    steps = cfg.num_iterations * epochs * minibatches
    if steps > INT32_MAX:
        field_name = f"{name}.num_epochs" if epochs * minibatches > INT32_MAX else "total_steps"
        raise ConfigError(
            field_name,
            _get(cfg, field_name),
            f"training would make {cfg.num_iterations:,} iterations x {epochs:,} epochs x {minibatches:,} "
            f"minibatches = {steps:,} gradient steps; optax counts them in an int32 (at most {INT32_MAX:,})",
        )


def _get(cfg: Any, path: str) -> Any:
    """The value of a dotted field path (``"ppo.learning_rate"``) of a config (``"x.num_steps"`` of an
    algorithm x without a section: of its settings)."""
    head, _, rest = path.partition(".")
    if rest and isinstance(cfg, TrainConfig) and not hasattr(cfg, head) and head == base_algorithm(cfg.algo):
        return _get(cfg.onpolicy, rest)
    return functools.reduce(getattr, path.split("."), cfg)


def memory_estimate(cfg: TrainConfig) -> dict[str, tuple[str, int]]:
    """A lower bound of the memory the run needs, in bytes, per part: ``{part: (the field that sizes it,
    bytes)}``, for the MLP networks (``policy.network`` 'mlp'), in float32, with observations and actions of
    one dimension (the env is not built yet), all seeds together:

    - parameters: the actor's and the critic's weights and biases, their gradients, Adam's two moments
      and one anchor copy per active constraint;
    - activations: the widest hidden layer over the whole batch (the values of the rollout, computed
      in one call) plus every hidden layer of a minibatch, kept for the backward pass, of both networks;
    - rollout buffers: observations, final observations, actions, rewards, dones and truncations."""
    widths = list(cfg.policy.hidden_sizes)
    per_network = sum((a + 1) * b for a, b in zip([1, *widths], [*widths, 1], strict=True))
    params = 2 * per_network * cfg.num_seeds * (4 + len(cfg.constraints()))
    batch, mb = cfg.batch_size * cfg.num_seeds, cfg.minibatch_size * cfg.num_seeds
    activations = batch * max(widths) + 2 * 2 * mb * sum(widths)
    return {
        "parameters": ("policy.hidden_sizes", 4 * params),
        "activations": ("policy.hidden_sizes", 4 * activations),
        "rollout buffers": (f"{base_algorithm(cfg.algo)}.num_steps", 4 * 6 * batch),
    }


def machine_memory() -> int | None:
    """This machine's physical memory in bytes (``os.sysconf``), or None where the system does not say."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return None


def _gb(n: int) -> str:
    return f"{n / 1e9:,.1f} GB"


def check_memory(cfg: TrainConfig) -> None:
    """ConfigError, naming the field of the largest part and giving the estimate, when
    :func:`memory_estimate` exceeds :func:`machine_memory` (an MLP run only: a registered network's size
    is its own)."""
    total_memory = machine_memory()
    if cfg.policy.network != "mlp" or total_memory is None:
        return
    parts = memory_estimate(cfg)
    need = sum(b for _, b in parts.values())
    if need <= total_memory:
        return
    field_name = max(parts.values(), key=lambda p: p[1])[0]
    detail = ", ".join(f"{part} {_gb(b)}" for part, (_, b) in parts.items())
    raise ConfigError(
        field_name,
        _get(cfg, field_name),
        f"the run needs at least {_gb(need)} of memory ({detail}; estimated before compiling) but this "
        f"machine has {_gb(total_memory)}: use smaller hidden_sizes, num_envs or num_steps",
    )


USUAL_LIMITS = {"learning_rate": 0.1, "vf_coef": 10.0, "ent_coef": 1.0}
"""Magnitudes of the algorithm's settings above which a non-finite loss is the likely outcome
(:func:`likely_causes`); ``policy.log_std_init`` above 5 and an active ``proximity.k`` above 100 too."""


def _far(cfg: TrainConfig, path: str, limit: float) -> bool:
    return abs(_get(cfg, path)) > limit


def likely_causes(cfg: TrainConfig) -> str:
    """``"; likely cause: ppo.learning_rate=1e+30 (usually at most 0.1 in magnitude)"`` for the settings of ``cfg`` far
    outside their usual range (:data:`USUAL_LIMITS`), else ``""``: appended to a :class:`ModelError`."""
    name = base_algorithm(cfg.algo)
    limits = {f"{name}.{k}": v for k, v in USUAL_LIMITS.items()} | {"policy.log_std_init": 5.0}
    if cfg.constraints():
        limits["proximity.k"] = 100.0
    far = [f"{f}={_get(cfg, f):g} (usually at most {v:g} in magnitude)" for f, v in limits.items() if _far(cfg, f, v)]
    return f"; likely cause: {', '.join(far)}" if far else ""


def _check_exact(e: ExactConfig) -> None:
    _in_range("exact.noise", e.noise, 0.0, math.inf, hi_open=True)
    _positive("exact.max_steps", e.max_steps, integer=True)
    _positive("exact.tol", e.tol)
    _in_range("exact.step_size", e.step_size, 1e-6, 1.0)
    if not isinstance(e.fallback_steps, int) or isinstance(e.fallback_steps, bool) or e.fallback_steps < 0:
        raise ConfigError("exact.fallback_steps", e.fallback_steps, "must be an integer >= 0")


def _check_algorithm_settings(cfg: TrainConfig) -> None:
    """The active algorithm's hyperparameters (``ppo.*`` or ``a2c.*``), and none set for another one."""
    name = base_algorithm(cfg.algo)
    if not isinstance(cfg.algo_params, dict):
        raise ConfigError("algo_params", cfg.algo_params, "must be a dict of the algorithm's settings")
    if cfg.algo_params and name in SETTINGS:
        raise ConfigError("algo_params", cfg.algo_params, f"algo {cfg.algo!r} reads {name}.* (--{name}.*)")
    p = cfg.onpolicy
    for other, cls in SETTINGS.items():
        unused, default = getattr(cfg, other), cls()
        if other == name:
            continue
        changed = [f.name for f in dataclasses.fields(unused) if getattr(unused, f.name) != getattr(default, f.name)]
        if changed:
            moved = [f for f in changed if hasattr(p, f)]
            hint = f"set {', '.join(f'{name}.{f}' for f in moved)} instead" if moved else f"{other}.* is not used"
            raise ConfigError(
                f"{other}.{changed[0]}",
                getattr(unused, changed[0]),
                f"algo {cfg.algo!r} reads {name}.* (--{name}.*), not {other}.*: {hint}",
            )
    _positive(f"{name}.learning_rate", p.learning_rate)
    _positive(f"{name}.num_steps", p.num_steps, integer=True)
    p.check(name, cfg.num_envs)
    if cfg.total_steps < cfg.batch_size:
        raise ConfigError("total_steps", cfg.total_steps, f"must be at least one batch ({cfg.batch_size})")
    _in_range(f"{name}.gamma", p.gamma, 0.0, 1.0)
    _in_range(f"{name}.gae_lambda", p.gae_lambda, 0.0, 1.0)
    _in_range(f"{name}.vf_coef", p.vf_coef, 0.0, math.inf, hi_open=True)
    if not math.isfinite(p.ent_coef):
        raise ConfigError(f"{name}.ent_coef", p.ent_coef, "must be finite")
    _positive(f"{name}.max_grad_norm", p.max_grad_norm)
    _choice(f"{name}.optimizer", p.optimizer, ("adam", "sgd", "rmsprop"))
    _in_range(f"{name}.adam_eps", p.adam_eps, 0.0, 1.0, lo_open=True)


def to_dict(cfg: Any) -> dict[str, Any]:
    """A JSON-ready dict of a config dataclass."""
    return dataclasses.asdict(cfg)


def _upgrade(d: dict[str, Any]) -> dict[str, Any]:
    """A config dict written by proxrl 0.1 in today's layout: the update and the exact update's settings
    moved from ``proximity`` to the run; A2C's hyperparameters from ``ppo`` to ``a2c``."""
    d = dict(d)
    prox = dict(d.get("proximity") or {})
    for key in ("update", "exact"):
        if key in prox:
            d.setdefault(key, prox.pop(key))
    if "proximity" in d:
        d["proximity"] = prox
    if "extra_constraints" in d:
        d["extra_constraints"] = [
            {k: v for k, v in c.items() if k not in ("update", "exact")} for c in d["extra_constraints"]
        ]
    if str(d.get("algo", "")).endswith("a2c") and "a2c" not in d and "ppo" in d:
        shared = {f.name for f in dataclasses.fields(OnPolicyConfig)}
        d["a2c"] = {k: v for k, v in d.pop("ppo").items() if k in shared}
    return d


def from_dict(d: dict[str, Any]) -> TrainConfig:
    """Rebuild a :class:`TrainConfig` from :func:`to_dict` output (also of proxrl 0.1)."""

    def build(cls: type, data: dict[str, Any]) -> Any:
        kwargs = {}
        for f in dataclasses.fields(cls):
            if f.name not in data:
                continue
            v = data[f.name]
            if f.name in SETTINGS:
                v = build(SETTINGS[f.name], v)
            elif f.name == "policy":
                v = build(PolicyConfig, v)
            elif f.name == "proximity":
                v = build(ConstraintConfig, v)
            elif f.name == "extra_constraints":
                v = tuple(build(ConstraintConfig, x) for x in v)
            elif f.name == "exact":
                v = build(ExactConfig, v)
            elif f.name in ("hidden_sizes", "imports"):
                v = tuple(v)
            kwargs[f.name] = v
        return cls(**kwargs)

    return build(TrainConfig, _upgrade(d))
