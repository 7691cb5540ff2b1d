"""Configuration dataclasses and their validation.

Every field has a one-line docstring (it becomes ``proxrl train --help``). Validation runs at
construction of a run, before any compile or env step, and raises :class:`ConfigError` whose
message names the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from dataclasses import dataclass, field
from typing import Any, Literal

from proxrl.errors import ConfigError, closest
from proxrl.plugins import NETWORKS, EnvKwargs, Imports, import_modules
from proxrl.tasks import FAST_MUJOCO, JAX_PORTS

__all__ = [
    "A2CConfig",
    "ConfigError",
    "ConstraintConfig",
    "ExactConfig",
    "OnPolicyConfig",
    "PolicyConfig",
    "PPOConfig",
    "TrainConfig",
    "closest",
]


@dataclass
class PolicyConfig:
    """Actor and critic networks."""

    hidden_sizes: tuple[int, ...] = (64, 64)
    """Hidden layer widths of both the actor and the critic MLP."""
    activation: Literal["tanh", "relu"] = "tanh"
    """Hidden activation."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the Gaussian policy."""
    state_dependent_std: bool = False
    """If true the log-std is a head of the actor MLP; otherwise a state-independent parameter."""
    network: str = "mlp"
    """mlp: the actor and critic MLPs above; another name: a network registered with
    proxrl.nets.register_network (your own Flax modules; --import the module that registers it)."""


@dataclass
class OnPolicyConfig:
    """What every on-policy algorithm of proxrl reads: rollout, returns, loss weights, optimizer."""

    learning_rate: float = 3e-4
    """Adam (or SGD) step size."""
    anneal_lr: bool = True
    """Anneal the learning rate linearly to 0 over training."""
    num_steps: int = 256
    """Steps per environment per rollout; batch = num_envs * num_steps."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    vf_coef: float = 0.5
    """Value loss coefficient."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient (0 in the paper's PPO; the bonus is a baseline the paper compares against)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    norm_adv: bool = True
    """Normalise advantages per minibatch."""
    optimizer: Literal["adam", "sgd", "rmsprop"] = "adam"
    """Optimizer (rmsprop: decay 0.99, as A2C). SGD makes the exact update reduce to eq. (2) of the paper."""
    adam_eps: float = 1e-5
    """Adam epsilon."""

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
    """Passes over each rollout batch."""
    num_minibatches: int = 32
    """Minibatches per epoch; must divide the batch."""
    clip_coef: float = 0.2
    """PPO surrogate clipping epsilon."""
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
        _positive(f"{name}.clip_coef", self.clip_coef)


@dataclass
class A2CConfig(OnPolicyConfig):
    """A2C's hyperparameters (``--a2c.*``): one full-batch step per rollout. The defaults are the
    shared on-policy ones (SB3's A2C uses learning_rate 7e-4, rmsprop, num_steps 5, gae_lambda 1,
    norm_adv false: see experiments/a2c_hopper.toml)."""


SETTINGS: dict[str, type[OnPolicyConfig]] = {"ppo": PPOConfig, "a2c": A2CConfig}
"""The algorithms proxrl trains and the class of their settings, which :class:`TrainConfig` holds in the
field of the algorithm's name (``--ppo.*``, ``--a2c.*``). ``pc-<name>`` is the algorithm with the
proximity constraint(s); its loss is registered in :mod:`proxrl.algos`. Adding an algorithm: its loss
(``proxrl/algos/<name>.py`` and one line in ``proxrl.algos.ALGORITHMS``), its settings class here, an
entry in this table, a field of :class:`TrainConfig` and the two names in ``TrainConfig.algo``."""
ALGOS = tuple(n for base in SETTINGS for n in (base, f"pc-{base}"))


def base_algorithm(algo: str) -> str:
    """'pc-ppo' -> 'ppo': the algorithm without the proximity constraint."""
    return algo.removeprefix("pc-")


@dataclass
class ExactConfig:
    """Inner loop of the exact update (Algorithm 1)."""

    noise: float = 0.0
    """Std of the Gaussian noise added to theta_t before the inner loop (Algorithm 1's 'Noise')."""
    max_steps: int = 20
    """Cap on inner-loop iterations."""
    tol: float = 1e-7
    """Stop when the global L2 norm of the inner-loop change is below this."""
    step_size: float = 1.0
    """Inner-loop step (in the optimizer's preconditioned metric); 1.0 is a fixed-point iteration."""
    fallback_steps: int = 100
    """Cap on the L-BFGS steps that take over when a fixed-point step's residual grows (0: none)."""


ANCHORS = ("ema", "previous", "ema_statistic")
MAGNITUDES = ("constant", "exponential", "linear", "adaptive")
UPDATES = ("fast", "exact")


@dataclass
class ConstraintConfig:
    """One proximity constraint k * d(f(anchor), f(theta)) and how it is optimised."""

    statistic: str = "entropy"
    """Proximity statistic f: entropy | mean_action | log_std | std | distribution | value (or a registered name)."""
    distance: str = "squared"
    """Distance d: squared | absolute | huber | inverse_huber | kl."""
    anchor: str = "ema"
    """Anchor theta-tilde: ema (EMA of parameters) | previous (previous iterate) | ema_statistic (debiased EMA of f)."""
    decay: float = 0.99
    """EMA decay of the anchor, in [0, 1). Decay 0 equals 'previous'."""
    anchor_every: Literal["step", "iteration"] = "step"
    """Update the anchor after every gradient step or once per rollout iteration."""
    k: float = 0.01
    """Magnitude k of the proximity constraint (paper: 0.01)."""
    magnitude: str = "constant"
    """Schedule of k: constant | exponential | linear | adaptive."""
    k_decay: float = 0.999
    """Per-iteration factor of the exponential schedule."""
    k_final: float = 0.0
    """Final k of the linear schedule (reached at the end of training)."""
    target: float = 0.01
    """Target distance of the adaptive schedule (k doubles above 1.5x target, halves below target/1.5)."""
    huber_delta: float = 1.0
    """Delta of the Huber distance."""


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
    algo: Literal["ppo", "pc-ppo", "a2c", "pc-a2c"] = "pc-ppo"
    """ppo / a2c: the plain algorithm; pc-ppo / pc-a2c: with the proximity constraint(s) below. PPO reads
    --ppo.*, A2C (one full-batch step per rollout) --a2c.*."""
    seed: int = 0
    """Random seed (network init, sampling, env resets)."""
    num_seeds: int = 1
    """Train seeds seed, seed+1, ..., seed+num_seeds-1 together in one process: one vmapped update and one
    policy call per vector step for all of them, num_seeds * num_envs envs; each seed writes its own run
    directory run_dir/seed<s> (and run_dir/group.json describes the group)."""
    total_steps: int = 1_000_000
    """Total environment steps."""
    num_envs: int = 8
    """Number of vectorised environments."""
    env_backend: Literal["gymnasium", "gymnasium-sync", "envpool", "jax"] = "gymnasium"
    """gymnasium: Gymnasium's envs (gymnasium.make(env)); for Hopper-v5, Walker2d-v5, HalfCheetah-v5 and
    Ant-v5 stepped together by proxrl.fast_mujoco (bit-identical to SyncVectorEnv, 1.2-1.5x faster), else in
    Gymnasium's SyncVectorEnv; gymnasium-sync: always SyncVectorEnv (the reference); envpool: EnvPool's
    C++ vector env (pip install 'proxrl[envpool]'; its own MuJoCo build, see docs/envpool.md); jax: fully
    on the device (CPU or GPU), the env's JAX port (Hopper-v5 on MuJoCo MJX, pip install 'proxrl[mjx]'),
    rollout and update in compiled calls of device_iterations iterations (docs/gpu.md)."""
    device_iterations: int = 1
    """With env_backend jax: iterations (rollout + update) per compiled call (a lax.scan); checkpoints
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
    """Clip normalised observations to [-clip_obs, clip_obs]."""
    clip_reward: float = 10.0
    """Clip scaled rewards to [-clip_reward, clip_reward]."""
    checkpoint_every: int = 50
    """Write a checkpoint every N iterations (and at the end, and on SIGINT/SIGTERM); 0: not by count."""
    checkpoint_seconds: float = 120.0
    """Also write a checkpoint whenever this many seconds of wall time have passed since the last one, so
    that a killed run loses at most that much work however long its iterations; 0: not by time."""
    keep_checkpoints: int = 3
    """Number of most recent checkpoints kept."""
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
        """The hyperparameters of ``algo``: the field of its name (``ppo`` for PPO and PC-PPO, ...)."""
        return getattr(self, base_algorithm(self.algo))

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


def _positive(name: str, value: float, integer: bool = False) -> None:
    if integer:
        if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise ConfigError(name, value, "must be a positive integer")
        return
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ConfigError(name, value, "must be a finite number > 0")


def _in_range(name: str, value: float, lo: float, hi: float, hi_open: bool = False) -> None:
    ok = isinstance(value, (int, float)) and math.isfinite(value) and lo <= value
    ok = ok and (value < hi if hi_open else value <= hi)
    if not ok:
        raise ConfigError(name, value, f"must be in [{lo}, {hi}{')' if hi_open else ']'}")


def _choice(name: str, value: str, options: tuple[str, ...] | list[str]) -> None:
    if value not in options:
        raise ConfigError(name, value, f"must be one of {', '.join(options)}{closest(str(value), options)}")


def validate_constraint(c: ConstraintConfig, prefix: str = "proximity", update: str = "fast") -> None:
    """Check one constraint's fields (``update``: the run's); combinations needing the policy are checked
    when the learner is built (:func:`proxrl.learner.build_constraints`)."""
    from proxrl.proximity import distances, statistics

    _choice(f"{prefix}.statistic", c.statistic, sorted(statistics.REGISTRY))
    _choice(f"{prefix}.distance", c.distance, sorted(distances.REGISTRY))
    _choice(f"{prefix}.anchor", c.anchor, ANCHORS)
    _choice(f"{prefix}.magnitude", c.magnitude, MAGNITUDES)
    _choice(f"{prefix}.anchor_every", c.anchor_every, ("step", "iteration"))
    _in_range(f"{prefix}.decay", c.decay, 0.0, 1.0, hi_open=True)
    _in_range(f"{prefix}.k", c.k, 0.0, math.inf, hi_open=True)
    _in_range(f"{prefix}.k_decay", c.k_decay, 0.0, 1.0)
    _in_range(f"{prefix}.k_final", c.k_final, 0.0, math.inf, hi_open=True)
    _positive(f"{prefix}.target", c.target)
    _positive(f"{prefix}.huber_delta", c.huber_delta)
    follows_params = c.anchor == "previous" or (c.anchor == "ema" and c.decay == 0)
    if follows_params and update == "fast" and c.anchor_every == "step" and c.k > 0:
        warnings.warn(
            f"{prefix}: with the fast update, an anchor moved to the current parameters at every step "
            f"(anchor={c.anchor!r}, decay={c.decay}, anchor_every='step') makes the penalty's gradient zero: "
            "the constraint has no effect. Use anchor_every='iteration', an EMA decay > 0, or update='exact'.",
            stacklevel=3,
        )
    stat = statistics.REGISTRY[c.statistic]
    dist = distances.REGISTRY[c.distance]
    if dist.needs_distribution and stat.kind != "distribution":
        raise ConfigError(
            f"{prefix}.distance",
            c.distance,
            f"the KL distance needs a distribution statistic (e.g. 'distribution'), not '{c.statistic}' ({stat.kind})",
        )
    if stat.kind == "distribution" and not dist.needs_distribution:
        raise ConfigError(
            f"{prefix}.distance", c.distance, f"statistic '{c.statistic}' is a distribution: use distance 'kl'"
        )
    if c.anchor == "ema_statistic" and stat.per_state:
        raise ConfigError(
            f"{prefix}.anchor",
            c.anchor,
            f"statistic '{c.statistic}' is per state, an EMA of it across batches is meaningless; "
            "use 'ema' or 'previous'",
        )


def _check_on_device(cfg: TrainConfig) -> None:
    """What env_backend 'jax' (proxrl.ondevice) supports: a JAX port, one seed, the env's defaults."""
    if cfg.env not in JAX_PORTS:
        raise ConfigError("env", cfg.env, f"has no JAX port for env_backend 'jax'; available: {', '.join(JAX_PORTS)}")
    if cfg.num_seeds != 1:
        raise ConfigError("num_seeds", cfg.num_seeds, "env_backend 'jax' trains one seed per run (num_seeds=1)")
    if cfg.env_kwargs:
        raise ConfigError("env_kwargs", cfg.env_kwargs, "is not supported with env_backend 'jax'")
    if cfg.env_processes not in (1, "auto"):
        raise ConfigError("env_processes", cfg.env_processes, "env_backend 'jax' steps the envs on the device: use 1")


def _check_env_processes(cfg: TrainConfig) -> None:
    if cfg.env_processes == "auto":
        return  # resolved when the run starts (proxrl.env_workers.resolve_env_processes)
    v = cfg.env_processes
    if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
        raise ConfigError("env_processes", v, "must be 'auto' or a positive integer (1 steps the envs in this process)")
    if cfg.env_processes == 1:
        return
    if cfg.env_kwargs:
        raise ConfigError("env_processes", cfg.env_processes, "above 1 needs the env's default kwargs (no env_kwargs)")
    if cfg.env_backend != "gymnasium" or cfg.env not in FAST_MUJOCO:
        raise ConfigError(
            "env_processes",
            cfg.env_processes,
            f"above 1 needs env_backend 'gymnasium' and one of {sorted(FAST_MUJOCO)} "
            f"(got env_backend '{cfg.env_backend}', env '{cfg.env}')",
        )
    if os.name != "posix":
        raise ConfigError("env_processes", cfg.env_processes, f"above 1 needs a POSIX system (this is {os.name})")
    n = cfg.num_envs * cfg.num_seeds
    if cfg.env_processes > n:
        raise ConfigError("env_processes", cfg.env_processes, f"must be at most num_envs * num_seeds = {n}")


def validate(cfg: TrainConfig) -> None:
    """Validate a :class:`TrainConfig`; raise :class:`ConfigError` on the first bad field.

    Imports the modules of ``cfg.imports`` first (they may register the statistics, distances or envs
    that the config names)."""
    if isinstance(cfg.imports, str) or not all(isinstance(m, str) and m for m in cfg.imports):
        raise ConfigError("imports", cfg.imports, "must be a tuple of module names")
    import_modules(cfg.imports)
    if not isinstance(cfg.env, str) or not cfg.env:
        raise ConfigError("env", cfg.env, "must be a registered Gymnasium id such as 'Hopper-v5'")
    if not isinstance(cfg.env_kwargs, dict) or not all(isinstance(k, str) for k in cfg.env_kwargs):
        raise ConfigError("env_kwargs", cfg.env_kwargs, "must be a dict of keyword arguments (str keys)")
    if cfg.env_kwargs and cfg.env_backend == "envpool":
        raise ConfigError("env_kwargs", cfg.env_kwargs, "is not supported with env_backend 'envpool'")
    _choice("algo", cfg.algo, ALGOS)
    _choice("env_backend", cfg.env_backend, ("gymnasium", "gymnasium-sync", "envpool", "jax"))
    _positive("device_iterations", cfg.device_iterations, integer=True)
    if cfg.env_backend == "jax":
        _check_on_device(cfg)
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
    if not math.isfinite(cfg.policy.log_std_init):
        raise ConfigError("policy.log_std_init", cfg.policy.log_std_init, "must be finite")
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
    for i, c in enumerate(cfg.constraints()):
        validate_constraint(c, "proximity" if i == 0 else f"extra_constraints[{i - 1}]", cfg.update)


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
    _positive(f"{name}.adam_eps", p.adam_eps)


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
