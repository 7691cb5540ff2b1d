"""proxrl sweep: spec parsing, overrides, local and Ray backends, summarize."""

import csv
import json

import pytest

from proxrl import ConfigError, TrainConfig
from proxrl.cli import main
from proxrl.runsets.sweep import apply_overrides, configurations, load_spec, summarize_sweep

SPEC = """
name = "tiny"
seeds = [0, 1]

[base]
env = "InvertedPendulum-v5"
total_steps = 512
num_envs = 2
"ppo.num_steps" = 128
"ppo.num_minibatches" = 4
"ppo.num_epochs" = 1

[grid]
algo = ["ppo", "pc-ppo"]
"""


def test_overrides_reach_nested_fields_and_typos_are_named():
    cfg = apply_overrides(TrainConfig(), {"proximity.k": 0.5, "policy.hidden_sizes": [32, 32], "algo": "ppo"})
    assert cfg.proximity.k == 0.5 and cfg.policy.hidden_sizes == (32, 32) and cfg.algo == "ppo"
    with pytest.raises(ConfigError, match=r"'lerning_rate' is not a field of PPOConfig \(did you mean 'learning_rate'"):
        apply_overrides(TrainConfig(), {"ppo.lerning_rate": 1e-3})


def test_grid_times_random_samples(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(
        '[grid]\nalgo = ["ppo", "pc-ppo"]\n[random]\nn = 3\nsample_seed = 1\n'
        '"ppo.learning_rate" = {log_uniform = [1e-4, 1e-3]}\n'
    )
    combos = configurations(load_spec(spec))
    assert len(combos) == 6
    lrs = {c["ppo.learning_rate"] for c in combos}
    assert len(lrs) == 3 and all(1e-4 <= x <= 1e-3 for x in lrs)
    assert configurations(load_spec(spec)) == combos  # seeded


def test_exclude_drops_matching_grid_cells_and_names_bad_keys(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(
        'exclude = [{algo = "ppo", "proximity.k" = 0.1}]\n'
        '[grid]\nalgo = ["ppo", "pc-ppo"]\n"proximity.k" = [0.01, 0.1]\n'
    )
    combos = configurations(load_spec(spec))
    assert len(combos) == 3 and {"algo": "ppo", "proximity.k": 0.1} not in combos
    assert {"algo": "pc-ppo", "proximity.k": 0.1} in combos
    spec.write_text(
        'exclude = [{algo = "ppo", "proximity.kk" = 0.1}]\n[grid]\nalgo = ["ppo"]\n"proximity.k" = [0.01]\n'
    )
    with pytest.raises(ConfigError, match=r"exclude.proximity.kk.*must be a grid key"):
        load_spec(spec)


def test_listed_configs_cross_the_grid_and_bad_ones_are_named(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(
        '[grid]\n"ppo.num_epochs" = [1, 2]\n'
        '[[configs]]\nalgo = "ppo"\n"ppo.ent_coef" = 0.01\n'
        '[[configs]]\nalgo = "pc-ppo"\n"proximity.k" = 0.1\n'
    )
    combos = configurations(load_spec(spec))
    assert combos == [
        {"ppo.num_epochs": 1, "algo": "ppo", "ppo.ent_coef": 0.01},
        {"ppo.num_epochs": 1, "algo": "pc-ppo", "proximity.k": 0.1},
        {"ppo.num_epochs": 2, "algo": "ppo", "ppo.ent_coef": 0.01},
        {"ppo.num_epochs": 2, "algo": "pc-ppo", "proximity.k": 0.1},
    ]
    cfgs = [apply_overrides(TrainConfig(), c) for c in combos]
    assert [(c.algo, c.ppo.ent_coef, c.proximity.k) for c in cfgs[:2]] == [("ppo", 0.01, 0.01), ("pc-ppo", 0.0, 0.1)]
    spec.write_text('[[configs]]\nalgo = "ppo"\n[[configs]]\n')
    with pytest.raises(ConfigError, match=r"configs.*must be a list of non-empty tables"):
        load_spec(spec)
    spec.write_text("configs = 3\n")
    with pytest.raises(ConfigError, match=r"configs"):
        load_spec(spec)


def _check_sweep(out, trials=4):
    manifest = json.loads((out / "sweep.json").read_text())
    assert len(manifest["trials"]) == trials
    for t in manifest["trials"]:
        with open(f"{out}/trials/{t['run_dir'].split('/')[-1]}/metrics.csv") as fh:
            assert len(list(csv.DictReader(fh))) == 2
    rows = summarize_sweep(out)
    assert sorted(r["algo"] for r in rows) == ["pc-ppo", "ppo"] and all(r["trials"] == trials // 2 for r in rows)
    assert rows[0]["final_iqm"] >= rows[1]["final_iqm"]


@pytest.mark.slow
def test_local_sweep_and_summarize(tmp_path, capsys):
    spec = tmp_path / "tiny.toml"
    spec.write_text(SPEC)
    out = tmp_path / "sweep"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "2"]) == 0
    _check_sweep(out)
    assert main(["sweep", str(spec), "--out", str(out)]) == 0  # resumable: nothing to do
    assert "4/4 runs already done" in capsys.readouterr().out
    assert main(["summarize", str(out)]) == 0
    assert "pc-ppo" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one Ray instance at a time (conftest.py)
def test_ray_sweep_on_a_local_loopback_instance(tmp_path):
    pytest.importorskip("ray.tune")
    spec = tmp_path / "tiny.toml"
    spec.write_text(SPEC.replace("seeds = [0, 1]", "seeds = [0]"))
    out = tmp_path / "sweep"
    import warnings

    import jax.numpy as jnp

    jnp.zeros(1).block_until_ready()  # JAX initialised in this process, as after any other test
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["sweep", str(spec), "--out", str(out), "--backend", "ray"]) == 0
    assert not [w for w in caught if "os.fork()" in str(w.message)], "Ray's start warned about os.fork()"
    _check_sweep(out, trials=2)


def test_spec_base_and_cli_import_reach_user_envs_and_kwargs(tmp_path, monkeypatch):
    from proxrl.runsets.sweep import sweep_units

    (tmp_path / "sweepplug.py").write_text(
        "import gymnasium as gym\n"
        "gym.register('SweepPendulum-v0', entry_point='gymnasium.envs.classic_control.pendulum:PendulumEnv',"
        " max_episode_steps=200)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = {
        "base": {"env": "sweepplug:SweepPendulum-v0", "env_kwargs": {"g": 9.81}, "imports": ["sweepplug"]},
        "grid": {"algo": ["ppo"]},
    }
    ((unit, _),) = sweep_units(spec, tmp_path / "out")
    assert unit.config.env_kwargs == {"g": 9.81} and unit.config.imports == ("sweepplug",)
    spec["base"]["imports"] = ["sweepplug_missing"]
    with pytest.raises(ConfigError, match="imports='sweepplug_missing'"):
        sweep_units(spec, tmp_path / "out")
