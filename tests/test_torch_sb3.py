"""proxrl.sb3.PCPPO: k = 0 is SB3's PPO, save -> load -> continue is an uninterrupted run, and it works with
VecNormalize, callbacks, evaluate_policy and RL Zoo style dict hyperparameters."""

from __future__ import annotations

import random
import warnings

import numpy as np
import pytest

torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

import proxrl.torch as pxt  # noqa: E402
from proxrl.sb3 import PCPPO  # noqa: E402

torch.set_num_threads(1)

SMALL = dict(n_steps=64, batch_size=32, n_epochs=2, seed=3, device="cpu", policy_kwargs=dict(net_arch=[16, 16]))


def _params(model) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().numpy().copy() for k, v in model.policy.state_dict().items()}


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Pendulum-v1"])
def test_k0_equals_sb3_ppo(env_id):
    steps = 3 * 64 * 2
    ppo = PPO("MlpPolicy", make_vec_env(env_id, n_envs=2, seed=3), clip_range_vf=0.2, **SMALL)
    ppo.learn(steps)
    pc = PCPPO("MlpPolicy", make_vec_env(env_id, n_envs=2, seed=3), clip_range_vf=0.2, proximity={"k": 0.0}, **SMALL)
    pc.learn(steps)
    a, b = _params(ppo), _params(pc)
    assert a.keys() == b.keys()
    err = max(float(np.max(np.abs(a[k] - b[k]))) for k in a)
    moved = max(float(np.max(np.abs(a[k] - _params(PPO("MlpPolicy", env_id, **SMALL))[k]))) for k in a)
    assert moved > 1e-3  # training changed the parameters
    assert err == 0.0, err


def test_penalty_changes_training_and_anchor_moves():
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=3)
    pc = PCPPO("MlpPolicy", env, proximity={"k": 10.0, "decay": 0.9}, **SMALL)
    a0 = {k: v.clone() for k, v in pc.proximity_states.state[0].anchor.params.items()}
    pc.learn(256)
    a1 = pc.proximity_states.state[0].anchor.params
    assert max(float((a1[k] - a0[k]).abs().max()) for k in a0) > 0
    ppo = PPO("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2, seed=3), **SMALL)
    ppo.learn(256)
    assert not np.allclose(_params(ppo)["log_std"], _params(pc)["log_std"])


def _rng_state():
    return torch.get_rng_state(), np.random.get_state(), random.getstate()


def _set_rng_state(s):
    torch.set_rng_state(s[0])
    np.random.set_state(s[1])
    random.setstate(s[2])


def test_save_load_continue_equals_uninterrupted(tmp_path):
    prox = [{"k": 0.5, "decay": 0.9}, {"statistic": "log_std", "distance": "huber", "anchor": "ema_statistic"}]
    kw = dict(proximity=prox, **SMALL)
    env_a = VecNormalize(make_vec_env("Pendulum-v1", n_envs=2, seed=3))
    a = PCPPO("MlpPolicy", env_a, **kw)
    a.learn(256)
    a.learn(256, reset_num_timesteps=False)

    env_b = VecNormalize(make_vec_env("Pendulum-v1", n_envs=2, seed=3))
    b = PCPPO("MlpPolicy", env_b, **kw)
    b.learn(256)
    b.save(tmp_path / "model")
    rng = _rng_state()  # SB3 does not save RNG states and load reseeds: carry them over by hand
    saved = b.proximity_states.state_dict()
    del b
    c = PCPPO.load(tmp_path / "model", env=env_b, force_reset=False, device="cpu")
    _set_rng_state(rng)
    loaded = c.proximity_states.state_dict()
    for name in saved:  # the anchors and k came back from the file
        assert float(loaded[name]["magnitude"]["k"]) == float(saved[name]["magnitude"]["k"])
    assert int(loaded["log_std"]["anchor"]["count"]) == int(saved["log_std"]["anchor"]["count"]) > 0
    assert torch.equal(
        loaded["entropy"]["anchor"]["params"]["log_std"], saved["entropy"]["anchor"]["params"]["log_std"]
    )
    c.learn(256, reset_num_timesteps=False)
    pa, pc = _params(a), _params(c)
    assert max(float(np.max(np.abs(pa[k] - pc[k]))) for k in pa) == 0.0
    sa, sc = a.proximity_states.state_dict(), c.proximity_states.state_dict()
    assert torch.equal(sa["entropy"]["anchor"]["params"]["log_std"], sc["entropy"]["anchor"]["params"]["log_std"])


class _Count(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.steps = 0
        self.rollouts = 0

    def _on_step(self) -> bool:
        self.steps += 1
        return True

    def _on_rollout_end(self) -> None:
        self.rollouts += 1


def test_vecnormalize_callback_evaluate_and_logger(tmp_path):
    env = VecNormalize(make_vec_env("CartPole-v1", n_envs=2, seed=0))
    model = PCPPO(
        "MlpPolicy", env, proximity=pxt.constraint("entropy", "squared", pxt.anchors.ema(0.99), k=0.01), **SMALL
    )
    model.set_logger(configure(str(tmp_path), ["csv"]))
    cb = _Count()
    model.learn(256, callback=cb)
    assert cb.steps == 128 and cb.rollouts == 2
    env.training = False
    mean, std = evaluate_policy(model, env, n_eval_episodes=2)
    assert np.isfinite(mean)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for key in ("statistic", "anchor", "distance", "penalty", "k"):
        assert f"proximity/entropy/{key}" in header
    assert "train/value_loss" in header and "rollout/ep_rew_mean" in header


def test_zoo_style_hyperparameters():
    hp = {"n_steps": 64, "batch_size": 32, "n_epochs": 1, "learning_rate": 3e-4, "policy_kwargs": dict(net_arch=[8])}
    hp["proximity"] = "{'statistic': 'entropy', 'distance': 'squared', 'anchor': 'ema', 'decay': 0.99, 'k': 0.01}"
    model = PCPPO("MlpPolicy", "CartPole-v1", device="cpu", **hp)
    assert model.proximity.constraints[0].name == "entropy"
    with pytest.raises(ValueError):
        PCPPO("MlpPolicy", "CartPole-v1", proximity={"update": "exact"}, **SMALL)  # that is proximity_update
    with pytest.raises(ValueError):
        PCPPO("MlpPolicy", "CartPole-v1", proximity_update="exactly", **SMALL)
    with pytest.raises(ValueError):
        PCPPO("MlpPolicy", "CartPole-v1", proximity={"kk": 1}, **SMALL)


def test_constraint_checks():
    with pytest.raises(ValueError, match="per.state"):
        PCPPO("MlpPolicy", "Pendulum-v1", proximity={"statistic": "mean_action", "anchor": "ema_statistic"}, **SMALL)
    with pytest.warns(UserWarning, match="no effect"):
        PCPPO("MlpPolicy", "Pendulum-v1", proximity={"anchor": "previous"}, **SMALL)
    two = PCPPO("MlpPolicy", "Pendulum-v1", proximity=[{}, {"statistic": "mean_action", "k": 0.1}], **SMALL)
    assert [c.name for c in two.proximity.constraints] == ["entropy", "mean_action"]


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Pendulum-v1"])
def test_policy_output_is_sb3s_distribution(env_id):
    from proxrl.sb3 import policy_output

    model = PPO("MlpPolicy", env_id, **SMALL)
    obs = torch.as_tensor(np.stack([model.observation_space.sample() for _ in range(5)]))
    out = policy_output(model.policy, obs)
    dist = model.policy.get_distribution(obs)
    with torch.no_grad():
        assert torch.allclose(pxt.statistics.entropy(out), dist.entropy().mean())
        assert torch.allclose(out.value, model.policy.predict_values(obs).flatten())
        if out.is_categorical:
            assert torch.allclose(torch.log_softmax(out.logits, -1), dist.distribution.logits)
        else:
            assert torch.equal(out.mean, dist.distribution.mean)
            assert torch.equal(out.log_std.exp(), dist.distribution.stddev)


def test_exact_update():
    steps = 2 * 64 * 2
    ppo = PPO("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2, seed=3), **SMALL)
    ppo.learn(steps)
    ex0 = PCPPO(
        "MlpPolicy",
        make_vec_env("Pendulum-v1", n_envs=2, seed=3),
        proximity={"k": 0.0},
        proximity_update="exact",
        **SMALL,
    )
    ex0.learn(steps)
    a, b = _params(ppo), _params(ex0)
    assert max(float(np.max(np.abs(a[k] - b[k]))) for k in a) < 1e-5  # Algorithm 1 with k = 0 is the plain step
    ex = PCPPO(
        "MlpPolicy",
        make_vec_env("Pendulum-v1", n_envs=2, seed=3),
        proximity={"k": 5.0, "decay": 0.9},
        proximity_update="exact",
        proximity_exact={"max_steps": 5},
        **SMALL,
    )
    ex.learn(steps)
    logged = ex.logger.name_to_value
    assert logged["proximity/exact/inner_steps"] >= 1 and np.isfinite(logged["proximity/exact/residual"])
    assert not np.allclose(_params(ex)["log_std"], a["log_std"])

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        PCPPO("MlpPolicy", "Pendulum-v1", proximity={"anchor": "previous"}, proximity_update="exact", **SMALL)
