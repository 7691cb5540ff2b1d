"""End-to-end: learning, determinism, run directory, CLI, checkpoints."""

import csv
import json

import jax
import numpy as np
import pytest

from proxrl import A2CConfig, ConstraintConfig, PPOConfig, train
from proxrl.checkpoint import CheckpointError, latest_checkpoint, load_checkpoint
from proxrl.cli import main
from proxrl.train import load_run

TIME_COLUMNS = {"sps", "time", "charts/sps", "charts/time"}


def _strip_time(rows):
    return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in rows]


def _learning_config(small, algo, **kw):
    base = dict(algo=algo, total_steps=24_576, num_envs=4, ppo=PPOConfig(num_steps=256, num_minibatches=8))
    return small(**(base | kw))


def _final_return(result, episodes: int = 5):
    """The mean return of ``episodes`` deterministic evaluation episodes of the trained policy (seeds 100..104).

    Learning is judged on the final policy itself, not on the training episodes that happened to end in
    the last iterations: a policy that balances the pendulum for the whole window ends no episode there,
    and that is success, not a missing measurement. Evaluation episodes run to termination or the env's
    time limit (1,000 steps on InvertedPendulum-v5, 500 on CartPole-v1), so the value does not depend on
    the rollout window or on the CPU's float bits beyond what the policy does."""
    import gymnasium as gym

    from proxrl.evaluate import run_episodes
    from proxrl.policy import Policy

    cfg = result.config
    env = gym.make(cfg.env, **cfg.env_kwargs)
    try:
        policy = Policy(cfg, result.model, result.params, result.normalizer, env.observation_space, env.action_space)
        returns, _ = run_episodes(policy, env, episodes, seed=100, deterministic=True)
    finally:
        env.close()
    return float(np.mean(returns))


@pytest.mark.slow
def test_ppo_learns_inverted_pendulum(small):
    """Learning: PPO's first rollout falls within a few steps (< 30) and its final policy balances the pendulum
    (deterministic evaluation > 500 of the 1,000 a perfect one gets; it reaches 1,000 here)."""
    result = train(_learning_config(small, "ppo"))
    first = result.metrics[0]["charts/episodic_return"]
    assert first < 30  # a random policy balances for a few steps
    assert _final_return(result) > 500


@pytest.mark.slow
def test_pc_ppo_learns_and_large_k_keeps_entropy(small):
    """Learning: PC-PPO's final policy balances the pendulum (evaluation > 500 of 1,000); the constraint: at
    k = 10 the entropy drifts from its start by less than half of PPO's drift."""
    pc = train(_learning_config(small, "pc-ppo"))
    assert _final_return(pc) > 500
    ppo = train(_learning_config(small, "ppo", total_steps=8192))
    strong = train(_learning_config(small, "pc-ppo", total_steps=8192, proximity=ConstraintConfig(k=10.0)))
    h0 = ppo.metrics[0]["losses/entropy"]
    drift_ppo = abs(ppo.metrics[-1]["losses/entropy"] - h0)
    drift_pc = abs(strong.metrics[-1]["losses/entropy"] - h0)
    assert drift_pc < 0.5 * drift_ppo, (drift_pc, drift_ppo)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "pc-ppo"])
def test_categorical_policy_learns_cartpole(small, algo):
    """Learning with a Categorical policy: the first rollout's episodes are short (< 40) and the final policy
    keeps CartPole up (evaluation > 150 of the 500 a perfect one gets; it reaches 500 here)."""
    cfg = small(
        env="CartPole-v1",
        algo=algo,
        total_steps=40_960,
        num_envs=4,
        ppo=PPOConfig(num_steps=256, num_minibatches=8, num_epochs=4),
    )
    result = train(cfg)
    assert result.metrics[0]["charts/episodic_return"] < 40
    assert _final_return(result) > 150
    assert "charts/log_std" not in result.metrics[0]


@pytest.mark.parametrize("algo", ["ppo", "pc-ppo"])
def test_same_seed_same_numbers_different_seed_differs(small, algo):
    a = train(small(algo=algo))
    b = train(small(algo=algo))
    c = train(small(algo=algo, seed=1))
    assert _strip_time(a.metrics) == _strip_time(b.metrics)
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert _strip_time(a.metrics) != _strip_time(c.metrics)


def test_exact_update_trains(small):
    r = train(small(algo="pc-ppo", update="exact", proximity=ConstraintConfig(k=1.0)))
    assert r.metrics[-1]["proximity/inner_steps"] >= 1
    assert np.isfinite(r.metrics[-1]["losses/total"])


def test_cli_train_writes_run_dir_and_eval_reads_it(tmp_path, capsys):
    run = tmp_path / "run"
    argv = ["train", "--env", "InvertedPendulum-v5", "--algo", "pc-ppo", "--total-steps", "1024", "--num-envs", "2"]
    argv += ["--ppo.num-steps", "256", "--ppo.num-minibatches", "4", "--ppo.num-epochs", "2"]
    argv += ["--run-dir", str(run), "--no-progress", "--checkpoint-every", "1", "--keep-checkpoints", "2"]
    assert main(argv) == 0
    assert "done: 1024 steps" in capsys.readouterr().out
    meta = json.loads((run / "config.json").read_text())
    assert meta["config"]["env"] == "InvertedPendulum-v5" and "jax" in meta["versions"]
    import mujoco

    assert meta["versions"]["mujoco"] == mujoco.__version__  # the simulator's release, which the numbers need
    with open(run / "metrics.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["global_step"]) for r in rows] == [512, 1024]
    for col in [
        "episodic_return",
        "episodic_length",
        "entropy",
        "log_std",
        "approx_kl",
        "clipfrac",
        "policy_loss",
        "value_loss",
        "learning_rate",
        "explained_variance",
        "sps",
        "proximity/entropy/k",
    ]:
        assert col in rows[0], col
    assert list((run / "tb").glob("events.out.tfevents.*"))
    ckpts = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert ckpts == ["ckpt_00000001.msgpack", "ckpt_00000002.msgpack"]
    assert main(["eval", str(run), "--episodes", "2"]) == 0
    assert "2 episodes: return" in capsys.readouterr().out
    try:
        import moviepy  # noqa: F401
    except ImportError:  # no video support here: a one-line error that says how to get it
        assert main(["eval", str(run), "--episodes", "1", "--video"]) == 2
        err = capsys.readouterr().err
        assert "moviepy" in err and "proxrl[video]" in err and "MUJOCO_GL" in err


def test_checkpoint_restores_parameters_and_normaliser(tmp_path, small):
    result = train(small(run_dir=str(tmp_path / "r")))
    cfg, model, learner, normalizer, meta = load_run(tmp_path / "r")
    assert cfg == result.config and meta["iteration"] == 2
    for x, y in zip(jax.tree.leaves(result.learner), jax.tree.leaves(learner), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    np.testing.assert_array_equal(normalizer.obs_rms.mean, result.normalizer.obs_rms.mean)


def test_truncated_or_foreign_checkpoint_is_rejected(tmp_path, small):
    train(small(run_dir=str(tmp_path / "r")))
    path = latest_checkpoint(tmp_path / "r" / "checkpoints")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupted"):
        load_checkpoint(path)
    path.write_bytes(b"\x81\xa6format\xa3bad")
    with pytest.raises(CheckpointError, match="not a proxrl checkpoint"):
        load_checkpoint(path)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["a2c", "pc-a2c"])
def test_a2c_learns_inverted_pendulum(small, algo):
    """Learning with A2C: the first rollout falls within a few steps (< 30) and the final policy balances the
    pendulum (evaluation > 150 of 1,000; it reaches 1,000 here, often without ending an episode in the last
    iterations, which is why the final policy is evaluated rather than the last training episodes)."""
    cfg = small(
        algo=algo,
        total_steps=40_960,
        num_envs=8,
        ppo=PPOConfig(),
        a2c=A2CConfig(num_steps=16, learning_rate=7e-4, optimizer="rmsprop", norm_adv=False, anneal_lr=False),
    )
    result = train(cfg)
    assert result.metrics[0]["charts/episodic_return"] < 30
    assert _final_return(result) > 150
    assert "losses/clipfrac" not in result.metrics[0]
