"""Config validation: one clear error naming the field, the value and what is allowed."""

import dataclasses

import pytest

from proxrl import ConfigError, ConstraintConfig, PPOConfig, TrainConfig, train
from proxrl.config import A2CConfig, from_dict, to_dict, validate


def _cfg(**kw):
    return TrainConfig(progress=False, **kw)


@pytest.mark.parametrize(
    "cfg, field, fragment",
    [
        (_cfg(ppo=PPOConfig(learning_rate=-1e-3)), "ppo.learning_rate", "> 0"),
        (_cfg(ppo=PPOConfig(num_minibatches=30)), "ppo.num_minibatches", "must divide the batch"),
        (_cfg(num_envs=0), "num_envs", "positive integer"),
        (_cfg(env_processes=0), "env_processes", "must be 'auto' or a positive integer"),
        (_cfg(env_processes="two"), "env_processes", "must be 'auto' or a positive integer"),
        (_cfg(env_processes=True), "env_processes", "must be 'auto' or a positive integer"),
        (_cfg(env="Pendulum-v1", env_processes=2), "env_processes", "needs env_backend 'gymnasium' and one of"),
        (_cfg(env_backend="gymnasium-sync", env_processes=2), "env_processes", "got env_backend 'gymnasium-sync'"),
        (_cfg(num_envs=2, num_seeds=2, env_processes=5), "env_processes", "at most num_envs [*] num_seeds = 4"),
        (_cfg(ppo=PPOConfig(gamma=1.5)), "ppo.gamma", r"\[0.0, 1.0\]"),
        (_cfg(total_steps=100), "total_steps", "at least one batch"),
        (_cfg(proximity=ConstraintConfig(decay=1.0)), "proximity.decay", r"\[0.0, 1.0\)"),
        (_cfg(proximity=ConstraintConfig(decay=-0.1)), "proximity.decay", r"\[0.0, 1.0\)"),
        (_cfg(proximity=ConstraintConfig(k=-1.0)), "proximity.k", "must be in"),
        (_cfg(proximity=ConstraintConfig(statistic="entropi")), "proximity.statistic", "did you mean 'entropy'"),
        (_cfg(proximity=ConstraintConfig(distance="kl")), "proximity.distance", "needs a distribution statistic"),
        (_cfg(proximity=ConstraintConfig(statistic="distribution")), "proximity.distance", "use distance 'kl'"),
        (
            _cfg(proximity=ConstraintConfig(statistic="mean_action", anchor="ema_statistic")),
            "proximity.anchor",
            "per state",
        ),
        (_cfg(exact=dataclasses.replace(TrainConfig().exact, max_steps=0)), "exact.max_steps", "positive integer"),
        (_cfg(update="exakt"), "update", "did you mean 'exact'"),
        (_cfg(algo="a2c", ppo=PPOConfig(learning_rate=1e-3)), "ppo.learning_rate", "set a2c.learning_rate instead"),
        (_cfg(algo="a2c", ppo=PPOConfig(clip_coef=0.1)), "ppo.clip_coef", r"ppo\.\* is not used"),
        (_cfg(algo="ppo", a2c=A2CConfig(num_steps=5)), "a2c.num_steps", "set ppo.num_steps instead"),
        (_cfg(algo="a2c", a2c=A2CConfig(gamma=2.0)), "a2c.gamma", r"\[0.0, 1.0\]"),
    ],
)
def test_bad_values_name_field_value_and_allowed(cfg, field, fragment):
    with pytest.raises(ConfigError, match=fragment) as e:
        validate(cfg)
    assert e.value.field == field
    msg = str(e.value)
    assert msg.startswith(f"{field}=") and "\n" not in msg


def test_plain_ppo_still_validates_the_unused_proximity_fields():
    """Every setting is checked, used or not: a typo in an unused section is an error, not a silent no-op."""
    with pytest.raises(ConfigError, match=r"\[0.0, 1.0\)") as e:
        validate(_cfg(algo="ppo", proximity=ConstraintConfig(decay=5.0)))
    assert e.value.field == "proximity.decay"
    with pytest.raises(ConfigError, match="must be a registered statistic") as e:
        validate(_cfg(algo="ppo", proximity=ConstraintConfig(statistic="bogus")))
    assert e.value.field == "proximity.statistic"
    validate(_cfg(algo="ppo", proximity=ConstraintConfig(k=0.5)))  # in range: accepted (and unused)


def test_unknown_env_suggests_the_closest_id():
    with pytest.raises(ConfigError, match="did you mean 'Hopper-v5'") as e:
        train(_cfg(env="Hoper-v5"))
    assert e.value.field == "env"


def test_log_std_statistic_on_a_categorical_policy_is_refused():
    cfg = _cfg(
        env="CartPole-v1",
        num_envs=1,
        ppo=PPOConfig(num_steps=64, num_minibatches=4),
        proximity=ConstraintConfig(statistic="log_std"),
    )
    with pytest.raises(ConfigError, match="only for Gaussian policies; this policy is categorical") as e:
        train(cfg)
    assert e.value.field == "proximity.statistic"


def test_unsupported_observation_space_is_refused_clearly():
    with pytest.raises(ConfigError, match="only flat") as e:
        train(_cfg(env="Blackjack-v1", algo="ppo", num_envs=1, ppo=PPOConfig(num_steps=64, num_minibatches=4)))
    assert e.value.field == "env"


def test_config_round_trips_through_dict():
    cfg = _cfg(extra_constraints=(ConstraintConfig(statistic="mean_action", k=0.1),))
    assert from_dict(to_dict(cfg)) == cfg


def test_a_fast_update_whose_anchor_follows_the_params_every_step_warns():
    import warnings

    from proxrl import ConstraintConfig
    from proxrl.config import validate_constraint

    for c in (ConstraintConfig(anchor="previous"), ConstraintConfig(anchor="ema", decay=0.0)):
        with pytest.warns(UserWarning, match="gradient zero"):
            validate_constraint(c)
    for c, update in (
        (ConstraintConfig(anchor="previous", anchor_every="iteration"), "fast"),
        (ConstraintConfig(anchor="previous"), "exact"),
        (ConstraintConfig(anchor="ema", decay=0.99), "fast"),
        (ConstraintConfig(anchor="previous", k=0.0), "fast"),
    ):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            validate_constraint(c, update=update)


def test_a_config_of_proxrl_0_1_is_read_in_the_new_layout():
    """0.1 kept the update and the exact settings in proximity, and A2C's settings in ppo."""
    old = to_dict(TrainConfig(algo="pc-a2c"))
    del old["a2c"], old["update"], old["exact"]
    old["ppo"]["learning_rate"] = 7e-4
    old["proximity"] |= {"update": "exact", "exact": {"noise": 0.1, "max_steps": 5, "tol": 1e-6, "step_size": 1.0}}
    cfg = from_dict(old)
    assert cfg.update == "exact" and cfg.exact.noise == 0.1 and cfg.exact.max_steps == 5
    assert cfg.a2c.learning_rate == 7e-4 and cfg.ppo == PPOConfig()
    validate(cfg)


def test_moved_cli_flags_are_named():
    from proxrl.cli import moved_flag

    assert moved_flag(["--proximity.update", "exact"]) == "--proximity.update has moved to --update"
    assert moved_flag(["--proximity.exact.max-steps=3"]) == "--proximity.exact.max-steps has moved to --exact.max-steps"
    assert moved_flag(["--proximity.k", "0.1"]) is None


def test_the_algorithm_table_is_the_one_list():
    """Every algorithm is a registry entry with a loss and its settings class; those with a section of the
    config hold it in the field of their name, and both names are algo choices."""
    import typing

    from proxrl.algos import algorithm
    from proxrl.config import SETTINGS, algorithm_names
    from proxrl.registry import registry

    assert set(SETTINGS) == {"ppo", "a2c"} <= set(registry("algorithm"))
    hints = typing.get_type_hints(TrainConfig)
    for name, cls in SETTINGS.items():
        assert hints[name] is cls and registry("algorithm")[name].params is cls
        assert algorithm(f"pc-{name}").settings is cls and callable(algorithm(name).loss)
        assert isinstance(getattr(TrainConfig(), name), cls)
        assert TrainConfig(algo=f"pc-{name}").onpolicy is not None
    assert {"ppo", "pc-ppo", "a2c", "pc-a2c"} <= set(algorithm_names())
    assert TrainConfig(algo="a2c").schedule == (1, 1) and TrainConfig(algo="ppo").schedule == (10, 32)
    assert {f.name for f in dataclasses.fields(TrainConfig)} >= set(SETTINGS)
