"""Several seeds in one process (``num_seeds``): same numbers as separate runs, own run dirs, exact resume."""

import csv
import json

import jax
import numpy as np
import pytest

from proxrl import ConstraintConfig, PPOConfig, TrainConfig, train
from proxrl.checkpoint import latest_checkpoint
from proxrl.config import ConfigError, validate
from proxrl.onpolicy import Rollout, split_seeds
from proxrl.rundir import seed_configs
from proxrl.train import load_run, resume

TIME = {"sps", "time"}


def _cfg(run_dir=None, algo="pc-ppo", iterations=3, **kw):
    kw = {"seed": 5} | kw
    return TrainConfig(
        env="Hopper-v5",
        algo=algo,
        total_steps=iterations * 2 * 64,
        num_envs=2,
        ppo=PPOConfig(num_steps=64, num_minibatches=4, num_epochs=2),
        proximity=ConstraintConfig(anchor="ema", decay=0.9, k=0.5),
        run_dir=None if run_dir is None else str(run_dir),
        progress=False,
        tensorboard=False,
        checkpoint_every=1,
        **kw,
    )


def _rows(run_dir):
    with open(run_dir / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIME} for r in csv.DictReader(fh)]


def test_split_seeds_puts_each_env_block_on_its_own_seed():
    T, S, E = 3, 2, 4
    x = np.arange(T * S * E, dtype=np.float32).reshape(T, S * E)
    obs = np.arange(T * S * E * 2, dtype=np.float32).reshape(T, S * E, 2)
    r = Rollout(obs, x, x, x, x, obs, obs[0])
    out = split_seeds(r, S)
    assert out.rewards.shape == (S, T, E) and out.obs.shape == (S, T, E, 2) and out.last_obs.shape == (S, E, 2)
    # seed 1's block is envs E..2E-1 of every step
    np.testing.assert_array_equal(out.rewards[1], x[:, E:])
    np.testing.assert_array_equal(out.obs[0, 2], obs[2, :E])
    np.testing.assert_array_equal(out.last_obs[1], obs[0, E:])


@pytest.mark.slow
def test_each_seed_of_a_group_matches_its_own_single_seed_run():
    group = train(_cfg(num_seeds=2))
    assert [m.config.seed for m in group.members] == [5, 6]
    assert jax.tree.leaves(group.learner.params)[0].shape[0] == 2
    for member in group.members:
        single = train(_cfg(seed=member.config.seed))
        assert len(member.metrics) == len(single.metrics) == 3
        # the first rollout uses the same initial params: identical episodes
        assert member.metrics[0]["charts/episodic_return"] == single.metrics[0]["charts/episodic_return"]
        for a, b in zip(member.metrics, single.metrics, strict=True):
            # vmapped and plain XLA programs round differently; nothing else differs
            for key in ("charts/episodic_return", "losses/total", "losses/entropy", "proximity/entropy/distance"):
                np.testing.assert_allclose(a[key], b[key], rtol=1e-4, atol=1e-6, err_msg=key)
        flat_m = np.concatenate([np.ravel(x) for x in jax.tree.leaves(member.learner.params)])
        flat_s = np.concatenate([np.ravel(x) for x in jax.tree.leaves(single.learner.params)])
        np.testing.assert_allclose(flat_m, flat_s, rtol=1e-3, atol=1e-5)


def test_seeds_of_a_group_differ():
    group = train(_cfg(num_seeds=2, iterations=1))
    a, b = (np.ravel(jax.tree.leaves(m.learner.params)[0]) for m in group.members)
    assert not np.allclose(a, b)


@pytest.mark.slow
def test_group_writes_one_run_dir_per_seed_and_resumes_exactly(tmp_path):
    straight = _cfg(tmp_path / "straight", num_seeds=2, iterations=4)
    train(straight)
    g = json.loads((tmp_path / "straight" / "group.json").read_text())
    assert g["seeds"] == [5, 6] and g["config"]["num_seeds"] == 2
    for seed in (5, 6):
        d = tmp_path / "straight" / f"seed{seed}"
        cfg, _, learner, _, meta = load_run(d)  # each seed is an ordinary run
        assert cfg.seed == seed and cfg.num_seeds == 1 and meta["iteration"] == 4
        assert jax.tree.leaves(learner.params)[0].ndim <= 2  # not stacked

    split = _cfg(tmp_path / "split", num_seeds=2, iterations=4)
    stopped = {}

    def stop_after_two(it, row):
        if it == 1 and row["seed"] == 6:
            import os
            import signal

            stopped["yes"] = True
            os.kill(os.getpid(), signal.SIGTERM)

    first = train(split, callback=stop_after_two)
    assert stopped and first.interrupted
    assert len(first.members[0].metrics) == 2
    second = resume(tmp_path / "split")
    assert not second.interrupted and len(second.members[1].metrics) == 4
    for seed in (5, 6):
        assert _rows(tmp_path / "split" / f"seed{seed}") == _rows(tmp_path / "straight" / f"seed{seed}")


def test_group_resume_uses_the_latest_iteration_every_seed_has(tmp_path):
    cfg = _cfg(tmp_path / "g", num_seeds=2, iterations=3)
    train(cfg)
    # a kill between the seeds' checkpoint writes leaves seed 6 one iteration behind
    latest_checkpoint(tmp_path / "g" / "seed6" / "checkpoints").unlink()
    result = resume(tmp_path / "g")
    assert [len(m.metrics) for m in result.members] == [3, 3]
    assert _rows(tmp_path / "g" / "seed5")[-1]["iteration"] == "3"


def test_a_group_dir_is_not_overwritten(tmp_path):
    train(_cfg(tmp_path / "g", num_seeds=2, iterations=1))
    with pytest.raises(ConfigError, match="run_dir"):
        train(_cfg(tmp_path / "g", num_seeds=2, iterations=1))


def test_seed_configs_and_validation(tmp_path):
    cfgs = seed_configs(_cfg(tmp_path, num_seeds=3))
    assert [c.seed for c in cfgs] == [5, 6, 7]
    assert [c.run_dir for c in cfgs] == [str(tmp_path / f"seed{s}") for s in (5, 6, 7)]
    assert all(c.num_seeds == 1 for c in cfgs)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ConfigError, match="num_seeds"):
            validate(_cfg(num_seeds=bad))
    with pytest.raises(ConfigError, match="num_seeds"):
        validate(_cfg(seed=2**31 - 2, num_seeds=3))
