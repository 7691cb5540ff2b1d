"""From a :class:`~proxrl.config.TrainConfig` to the learner: network, loss, optimizer and proximity
constraints, built with :mod:`proxrl.proximity`'s public API like any user's loop would.

:func:`proxrl.formulas.settings.resolve` is the one place where the config's names (``statistic``,
``distance``, ``anchor``, ``magnitude``) and their parameters become core objects, for this trainer and
:mod:`proxrl.sb3` alike.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp

import proxrl.proximity as px
from proxrl import aot
from proxrl._jax_setup import init_lapack
from proxrl.algos import algorithm
from proxrl.config import ConfigError, ConstraintConfig, TrainConfig, validate_constraint
from proxrl.formulas.settings import resolve
from proxrl.nets import ActorCritic
from proxrl.onpolicy import Learner
from proxrl.updates import StepContext, make_optimizer, make_preconditioner
from proxrl.updates.common import learning_rate_schedule

__all__ = [
    "anchor_from_config",
    "build_constraints",
    "build_learner",
    "constraint_from_config",
    "magnitude_from_config",
]


def constraint_from_config(c: ConstraintConfig, num_iterations: int, name: str | None = None) -> px.Constraint:
    """The :class:`proxrl.proximity.Constraint` a :class:`ConstraintConfig` describes: the parts that
    :func:`proxrl.formulas.settings.resolve` (the one mapping, shared with :mod:`proxrl.sb3`) builds from
    the registry, k updated once per iteration (``num_iterations`` k-updates)."""
    return px.constraint(*resolve(c, num_updates=num_iterations).parts, name=name)


def anchor_from_config(c: ConstraintConfig) -> px.anchors.Anchor:
    """The anchor of ``c`` (:func:`constraint_from_config`'s)."""
    return resolve(c, num_updates=1).anchor


def magnitude_from_config(c: ConstraintConfig, num_iterations: int) -> px.magnitudes.Magnitude:
    """The k controller of ``c`` as JAX arrays (:func:`constraint_from_config`'s)."""
    return px.magnitudes.as_magnitude(resolve(c, num_updates=num_iterations).magnitude)


def build_constraints(
    configs: Sequence[ConstraintConfig], model: Any, num_iterations: int = 1, update: str = "fast"
) -> tuple[px.ConstraintSet, tuple[str, ...]]:
    """Validate ``configs`` against ``model`` and build the constraints and each one's ``anchor_every``.

    A constraint whose k is 0 for ever (k = 0 and any schedule but a linear one to k_final > 0) is
    inactive and left out, so that k = 0 is the plain algorithm bit for bit (even an unused penalty
    changes how XLA compiles the update). Repeated statistics are named ``entropy``, ``entropy_1``, ...
    """
    active, every = [], []
    for i, c in enumerate(configs):
        prefix = "proximity" if i == 0 else f"extra_constraints[{i - 1}]"
        resolved = validate_constraint(c, prefix, update, num_iterations)
        stat = resolved.statistic
        if stat.needs_gaussian and getattr(model, "kind", "gaussian") != "gaussian":
            raise ConfigError(
                f"{prefix}.statistic",
                c.statistic,
                f"is defined only for Gaussian policies; this policy is {model.kind} "
                "(use entropy, distribution or value)",
            )
        if resolved.inactive:
            continue  # k stays 0 for ever: the constraint is inactive
        active.append(px.constraint(*resolved.parts))
        every.append(c.anchor_every)
    return px.combine(*active), tuple(every)


def build_learner(
    cfg: TrainConfig, obs_dim: int, act_dim: int, model: ActorCritic | None = None
) -> tuple[ActorCritic, StepContext, Learner]:
    """Model, step context (loss, optimizer, constraints) and the initial learner state for ``cfg``.

    ``model`` defaults to a Gaussian actor-critic of ``obs_dim`` -> ``act_dim``."""
    init_lapack()  # the orthogonal initialisation's QR, without importing all of scipy.linalg
    model = model or ActorCritic.from_config(cfg.policy, obs_dim, act_dim)
    constraints, every = build_constraints(cfg.constraints(), model, cfg.num_iterations, cfg.update)
    epochs, minibatches = cfg.schedule
    settings, loss = cfg.onpolicy, algorithm(cfg.algo).loss
    schedule = learning_rate_schedule(
        settings.learning_rate, settings.anneal_lr, epochs * minibatches, cfg.num_iterations
    )
    optimizer = {"optimizer": settings.optimizer, "eps": settings.adam_eps}
    tx = make_optimizer(schedule, max_grad_norm=settings.max_grad_norm, **optimizer)

    def loss_fn(params: Any, batch: Any) -> Any:
        return loss(model, params, batch, settings)

    ctx = StepContext(
        model=model,
        loss_fn=loss_fn,
        policy_fn=model.outputs,
        tx=tx,
        schedule=schedule,
        constraints=constraints,
        anchor_every=every,
        update=cfg.update,
        exact=dataclasses.asdict(cfg.exact),
        preconditioner=make_preconditioner(schedule, **optimizer),
        nonfinite=cfg.nonfinite,
        num_epochs=epochs,
        num_minibatches=minibatches,
        program_key=aot.program_key(cfg, model, obs_dim, act_dim),
    )
    init = _initial_learner(model, constraints, tx, cfg.minibatch_size, obs_dim, ctx.program_key)
    return model, ctx, init(jax.random.PRNGKey(cfg.seed))


def _initial_learner(
    model: Any, constraints: px.ConstraintSet, tx: Any, batch: int, obs_dim: int, key: str | None = None
) -> Any:
    """``key -> Learner``: the initial parameters, optimizer state and constraint states, as one jitted call.

    Op by op (Flax's ``init``, each orthogonal initialiser, Optax's ``init``, the constraints' anchors) this
    was some 60 small programs, each traced, lowered and dispatched in every process (the persistent cache
    saves only their XLA compile): 2.3 s of a warm start on the loaded 2-core machine, against 1.1 s as one
    program (issue 36). The same operations give the same bits: every golden run's initial state (its tree,
    dtypes and bytes) was compared with the op-by-op one, and tests/test_golden.py checks the runs. ``key``
    (:func:`proxrl.aot.program_key`) saves its tracing and lowering between processes (:func:`proxrl.aot.jit`)."""

    def init(key: jax.Array) -> Learner:
        k_init, k_learner = jax.random.split(key)
        params = model.init(k_init)
        dummy_obs = jnp.zeros((batch, obs_dim), jnp.float32)
        cstates = constraints.init(params, model.outputs, dummy_obs)
        return Learner(params, tx.init(params), cstates, k_learner, jnp.zeros((), jnp.int32))

    return aot.jit(init, "init", None if key is None else f"{key}|batch={batch}")
