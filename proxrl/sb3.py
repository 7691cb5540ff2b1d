"""PC-PPO for Stable-Baselines3: :class:`PCPPO`, a drop-in for ``stable_baselines3.PPO`` with ``proximity=``.

PPO's clipped objective plus the proximity penalty of the paper. With the fast update (Algorithm 2,
the default) each minibatch minimises

    L(theta) = L_clip(theta) + c_v L_V(theta) - c_e H(theta) + sum_i k_i d_i(sg f_i(theta~_i), f_i(theta))

where f_i is evaluated on the SB3 policy's action distribution (and value) at the minibatch's
observations (after ``VecNormalize``, as the policy sees them). After every optimizer step each
anchor moves (``theta~ <- decay theta~ + (1 - decay) theta`` for the EMA); after every rollout each k
is updated with the rollout's mean distance. Everything else (rollouts, GAE, callbacks, schedules,
``predict``) is SB3's. The anchors and k travel in ``model.save`` (a ``proximity_states`` entry
beside ``policy`` and ``policy.optimizer``) and come back with ``PCPPO.load``.

With ``proximity_update="exact"`` (Algorithm 1) the optimizer steps on PPO's loss alone and
:func:`proxrl.torch.exact_step` then solves the proximal map of the penalty (docs/pytorch.md).

Example::

    from proxrl.sb3 import PCPPO
    model = PCPPO("MlpPolicy", "Hopper-v5", proximity=dict(statistic="entropy", distance="squared",
                                                           anchor="ema", decay=0.99, k=0.01))
    model.learn(1_000_000)

The logger records ``proximity/<name>/statistic|anchor|distance|penalty|k`` (means over the
rollout's minibatches) beside SB3's ``train/*`` keys.
"""

from __future__ import annotations

import ast
import dataclasses
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.distributions import CategoricalDistribution, DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.utils import explained_variance
from torch.nn import functional as F

import proxrl.torch as pxt
from proxrl.formulas.settings import resolve

__all__ = ["PCPPO", "policy_output", "make_constraints", "DEFAULT_PROXIMITY"]

#: The paper's PC-PPO constraint: the policy entropy, squared distance, EMA anchor (decay 0.99), k = 0.01.
DEFAULT_PROXIMITY: dict[str, Any] = {"statistic": "entropy", "distance": "squared", "anchor": "ema", "decay": 0.99}

ProximitySpec = pxt.Constraint | pxt.ConstraintSet | Mapping[str, Any] | str | Sequence[Any] | None


def policy_output(policy: ActorCriticPolicy, obs: torch.Tensor | dict[str, torch.Tensor]) -> pxt.PolicyOutput:
    """The :class:`proxrl.torch.PolicyOutput` of an SB3 actor-critic on a batch of observations.

    A diagonal Gaussian (``DiagGaussianDistribution``: mean = action_net(latent), log-std = the
    policy's state-independent ``log_std``, broadcast to the mean's shape) or a Categorical (logits =
    action_net(latent)); ``value`` = value_net(latent_vf). Observations are preprocessed by the policy
    (``extract_features``), as in ``evaluate_actions``.
    """
    features = policy.extract_features(obs)
    if policy.share_features_extractor:
        latent_pi, latent_vf = policy.mlp_extractor(features)
    else:
        pi_features, vf_features = features
        latent_pi = policy.mlp_extractor.forward_actor(pi_features)
        latent_vf = policy.mlp_extractor.forward_critic(vf_features)
    value = policy.value_net(latent_vf).flatten()
    head = policy.action_net(latent_pi)
    if isinstance(policy.action_dist, DiagGaussianDistribution):
        return pxt.PolicyOutput(mean=head, log_std=policy.log_std.expand_as(head), value=value)
    if isinstance(policy.action_dist, CategoricalDistribution):
        return pxt.PolicyOutput(logits=head, value=value)
    raise NotImplementedError(
        f"proxrl.sb3: {type(policy.action_dist).__name__} is not supported (a diagonal Gaussian without gSDE, "
        "or a Categorical); see docs/pytorch.md"
    )


def _settings_keys() -> set[str]:
    """The keys a ``proximity=dict(...)`` takes: a ConstraintConfig's (the trainer's), but ``anchor_every``
    (PCPPO moves the anchors after every optimizer step), plus ``name`` and ``num_updates``."""
    from proxrl.config import ConstraintConfig

    return ({f.name for f in dataclasses.fields(ConstraintConfig)} - {"anchor_every"}) | {"name", "num_updates"}


def _one(spec: Any) -> pxt.Constraint:
    """A :class:`proxrl.torch.Constraint` from a Constraint or a dict (RL Zoo style hyperparameters), by the
    trainer's own mapping (:func:`proxrl.formulas.settings.resolve`): the same names, parameters and defaults."""
    if isinstance(spec, pxt.Constraint):
        return spec
    if isinstance(spec, str):
        spec = ast.literal_eval(spec)
    if not isinstance(spec, Mapping):
        raise TypeError(f"proximity: {spec!r} is neither a proxrl.torch.Constraint nor a dict")
    from proxrl.config import ConstraintConfig

    known = _settings_keys()
    unknown = set(spec) - known
    if unknown:
        raise ValueError(
            f"proximity: unknown keys {sorted(unknown)}; known: {sorted(known)} (a plugin's parameters go in "
            "statistic_params, distance_params, anchor_params or magnitude_params)"
        )
    defaults = {f.name: getattr(ConstraintConfig(), f.name) for f in dataclasses.fields(ConstraintConfig)}
    s = {**defaults, **DEFAULT_PROXIMITY, **spec}
    resolved = resolve(s, num_updates=s.get("num_updates"))
    return pxt.constraint(*resolved.parts, name=s.get("name"))


def make_constraints(spec: ProximitySpec) -> pxt.ConstraintSet:
    """Everything ``PCPPO(proximity=...)`` accepts, as a :class:`proxrl.torch.ConstraintSet`.

    ``None`` is the paper's constraint (:data:`DEFAULT_PROXIMITY`, k = 0.01); a Constraint, a
    ConstraintSet, a dict with the keys of :data:`DEFAULT_PROXIMITY` (plus ``k``, ``magnitude``,
    ``k_decay``, ``k_final``, ``num_updates``, ``target``, ``huber_delta``, ``name``), its string
    form (``"{'k': 0.02}"``), or a list of any of these (summed, as :func:`proxrl.torch.combine`).
    """
    if spec is None:
        spec = dict(DEFAULT_PROXIMITY)
    if isinstance(spec, pxt.ConstraintSet):
        return spec
    if isinstance(spec, (pxt.Constraint, Mapping, str)):
        spec = [spec]
    constraints = pxt.combine(*(_one(s) for s in spec))
    for c in constraints.constraints:  # a Constraint given as it is was not resolved
        per_state = getattr(c.statistic, "per_state", False)
        if not c.anchor.tracks_params and per_state:
            raise ValueError(
                f"proximity {c.name!r}: an EMA of a per-state statistic is meaningless across minibatches "
                "(different states each time); use anchor='ema' or 'previous'"
            )
    return constraints


def _zeros_obs(space: spaces.Space, device: torch.device) -> Any:
    """One all-zero observation batch (B = 1) of ``space``: what the constraints are initialised on."""
    if isinstance(space, spaces.Dict):
        return {k: _zeros_obs(v, device) for k, v in space.spaces.items()}
    shape = () if isinstance(space, spaces.Discrete) else space.shape
    return torch.zeros((1, *shape), dtype=torch.float32, device=device)


class ProximityStates:
    """The constraints' states, saved by SB3 like a module (``state_dict``/``load_state_dict``, tensors only)."""

    def __init__(self, constraints: pxt.ConstraintSet, state: tuple[pxt.ConstraintState, ...]) -> None:
        self.constraints = constraints
        self.state = state

    def state_dict(self) -> dict[str, Any]:
        """``{constraint name: {anchor: ..., magnitude: {k, count}}}``."""
        return self.constraints.state_dict(self.state)

    def load_state_dict(self, d: dict[str, Any], strict: bool = True) -> None:
        """Restore what :meth:`state_dict` wrote (``strict``: the constraint names must match)."""
        names = {c.name for c in self.constraints.constraints}
        if strict and set(d) != names:
            raise ValueError(f"proximity states for {sorted(d)}, but the model's constraints are {sorted(names)}")
        self.state = self.constraints.load_state_dict(d)


class _Mean:
    """Running means of named scalars over a rollout's minibatches."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.counts: dict[str, int] = {}

    def add(self, name: str, value: float) -> None:
        self.sums[name] = self.sums.get(name, 0.0) + float(value)
        self.counts[name] = self.counts.get(name, 0) + 1

    def get(self, name: str) -> float:
        return self.sums[name] / self.counts[name] if self.counts.get(name) else float("nan")

    def items(self) -> list[tuple[str, float]]:
        return [(n, self.get(n)) for n in self.sums]


EXACT_DEFAULTS: dict[str, Any] = {"noise": 0.0, "step_size": 1.0, "tol": 1e-7, "max_steps": 20, "fallback_steps": 100}


class PCPPO(PPO):
    """``stable_baselines3.PPO`` with proximity constraints (PC-PPO).

    Takes PPO's arguments plus ``proximity`` (see :func:`make_constraints`; default: entropy, squared
    distance, EMA anchor with decay 0.99, k = 0.01), ``proximity_update`` (``"fast"``: Algorithm 2, the
    penalty added to the loss; ``"exact"``: Algorithm 1, :func:`proxrl.torch.exact_step` after
    the optimizer's step on PPO's loss alone) and ``proximity_exact`` (the inner loop's ``noise``,
    ``step_size``, ``tol``, ``max_steps``, ``fallback_steps``). With every k = 0 the fast update trains
    exactly as ``PPO`` (bit for bit); the exact update does up to rounding.
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        *args: Any,
        proximity: ProximitySpec = None,
        proximity_update: str = "fast",
        proximity_exact: Mapping[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        setup = kwargs.pop("_init_setup_model", True)
        super().__init__(policy, env, *args, _init_setup_model=False, **kwargs)
        if proximity_update not in ("fast", "exact"):
            raise ValueError(f"proximity_update={proximity_update!r}: use 'fast' or 'exact'")
        unknown = set(proximity_exact or {}) - set(EXACT_DEFAULTS)
        if unknown:
            raise ValueError(f"proximity_exact: unknown keys {sorted(unknown)}; known: {sorted(EXACT_DEFAULTS)}")
        self.proximity = make_constraints(proximity)
        self.proximity_update = proximity_update
        self.proximity_exact = {**EXACT_DEFAULTS, **(proximity_exact or {})}
        for c in self.proximity.constraints:
            if c.anchor.name == "previous" and proximity_update == "fast":
                warnings.warn(
                    f"proximity {c.name!r}: with the fast update, anchor='previous' (moved after every optimizer "
                    "step) gives the penalty zero gradient at every step: the constraint has no effect",
                    stacklevel=2,
                )
        if setup:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        obs = _zeros_obs(self.observation_space, self.device)
        with torch.no_grad():
            state = self.proximity.init(self.policy, policy_output, obs)
        self.proximity_states = ProximityStates(self.proximity, state)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "proximity_states"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [*state_dicts, "proximity_states"], variables

    def _minibatch_loss(
        self, batch: Any, clip: float, clip_vf: float | None
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, float], tuple[pxt.ConstraintAux, ...]]:
        """PPO's loss on one minibatch, the proximity penalty, and what to log.

        ratio r = exp(log pi(a|s) - log pi_old(a|s)); A normalised per minibatch when asked;
        L_clip = -mean min(r A, clip(r, 1 - eps, 1 + eps) A); L_V = mean (R - V_clipped)^2;
        loss = L_clip + c_e (-H) + c_v L_V + penalty.
        """
        act = batch.actions
        if isinstance(self.action_space, spaces.Discrete):
            act = act.long().flatten()
        v, logp, ent = self.policy.evaluate_actions(batch.observations, act)
        v = v.flatten()
        adv = batch.advantages
        if self.normalize_advantage and adv.numel() > 1:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        log_ratio = logp - batch.old_log_prob
        ratio = torch.exp(log_ratio)
        surrogate = -torch.min(adv * ratio, adv * torch.clamp(ratio, 1.0 - clip, 1.0 + clip)).mean()
        v_used = v if clip_vf is None else batch.old_values + torch.clamp(v - batch.old_values, -clip_vf, clip_vf)
        value_loss = F.mse_loss(batch.returns, v_used)
        neg_entropy = torch.mean(logp) if ent is None else -torch.mean(ent)
        penalty, aux = self.proximity.penalty(
            self.proximity_states.state, self.policy, policy_output, batch.observations
        )
        ppo_loss = surrogate + self.ent_coef * neg_entropy + self.vf_coef * value_loss
        with torch.no_grad():
            log = {
                "policy_gradient_loss": surrogate.item(),
                "value_loss": value_loss.item(),
                "entropy_loss": neg_entropy.item(),
                "clip_fraction": torch.mean((torch.abs(ratio - 1.0) > clip).float()).item(),
                "approx_kl": torch.mean(torch.expm1(log_ratio) - log_ratio).item(),
                "loss": (ppo_loss + penalty).item(),
            }
        return ppo_loss, penalty, log, aux

    def train(self) -> None:
        """n_epochs passes over the rollout in minibatches, each one optimizer step on PPO's loss + penalty
        (fast) or on PPO's loss followed by the proximal map of the penalty (exact); then the anchors move.
        After the last step each k is updated with its rollout-mean distance."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        progress = self._current_progress_remaining
        clip = float(self.clip_range(progress))
        clip_vf = None if self.clip_range_vf is None else float(self.clip_range_vf(progress))
        means, last_epoch_kl = _Mean(), _Mean()
        constraints = self.proximity
        distance_sums, n_steps = [0.0] * len(constraints.constraints), 0
        stop = False
        for _epoch in range(self.n_epochs):
            last_epoch_kl = _Mean()
            for batch in self.rollout_buffer.get(self.batch_size):
                ppo_loss, penalty, log, aux = self._minibatch_loss(batch, clip, clip_vf)
                last_epoch_kl.add("approx_kl", log["approx_kl"])
                if self.target_kl is not None and log["approx_kl"] > 1.5 * self.target_kl:
                    stop = True
                    if self.verbose >= 1:
                        print(f"Early stopping at epoch {_epoch}: approx_kl {log['approx_kl']:.3f}")
                    break
                self.policy.optimizer.zero_grad()
                if self.proximity_update == "fast":
                    (ppo_loss + penalty).backward()
                    torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                    self.policy.optimizer.step()
                else:
                    ppo_loss.backward()
                    torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                    state, obs = self.proximity_states.state, batch.observations
                    info = pxt.exact_step(
                        self.policy.optimizer,
                        [p for g in self.policy.optimizer.param_groups for p in g["params"]],
                        lambda: constraints.penalty(state, self.policy, policy_output, obs)[0],  # noqa: B023
                        **self.proximity_exact,
                    )
                    for name, value in info._asdict().items():
                        means.add(f"proximity/exact/{name}", value)
                self.proximity_states.state = constraints.update_anchor(self.proximity_states.state, self.policy, aux)
                for name, value in log.items():
                    means.add(name, value)
                for name, value in constraints.metrics(aux).items():
                    means.add(name, value.item())
                for i, a in enumerate(aux):  # k's update reads the penalty's typed aux, not a metric's name
                    distance_sums[i] += float(a.distance.detach())
                n_steps += 1
            self._n_updates += 1
            if stop:
                break
        distances = [d / n_steps if n_steps else float("nan") for d in distance_sums]
        if all(np.isfinite(d) for d in distances):
            self.proximity_states.state = constraints.update_magnitude(self.proximity_states.state, distances)

        rb = self.rollout_buffer
        for name in ("entropy_loss", "policy_gradient_loss", "value_loss", "clip_fraction"):
            self.logger.record(f"train/{name}", means.get(name))
        self.logger.record("train/approx_kl", last_epoch_kl.get("approx_kl"))
        self.logger.record("train/loss", means.get("loss"))
        self.logger.record("train/explained_variance", explained_variance(rb.values.flatten(), rb.returns.flatten()))
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", torch.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip)
        if clip_vf is not None:
            self.logger.record("train/clip_range_vf", clip_vf)
        for name, value in means.items():
            if name.startswith("proximity/"):
                self.logger.record(name, value)
        for c, s in zip(constraints.constraints, self.proximity_states.state, strict=True):
            self.logger.record(f"proximity/{c.name}/k_next", float(s.k))
