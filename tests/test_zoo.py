"""`python -m proxrl.zoo` (issue 34): PC-PPO through the RL Baselines3 Zoo's own train and enjoy, a few thousand
steps of CartPole-v1 (rl-zoo3 is a test extra; skipped where it is not installed)."""

from __future__ import annotations

import sys

import pytest

pytest.importorskip("rl_zoo3")
pytest.importorskip("stable_baselines3")

import rl_zoo3.utils  # noqa: E402

from proxrl import zoo  # noqa: E402
from proxrl.sb3 import PCPPO  # noqa: E402


def test_the_zoo_trains_and_enjoys_pcppo(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    small = ["--hyperparams", "n_envs:2", "n_steps:256", "n_epochs:1", "batch_size:128"]
    argv = ["--algo", "pcppo", "--env", "CartPole-v1", "-f", "logs", "--seed", "0"]
    assert zoo.main(["train", *argv, "-n", "2048", *small]) == 0
    run = tmp_path / "logs" / "pcppo" / "CartPole-v1_1"
    assert (run / "CartPole-v1.zip").is_file()
    assert "ppo.yml" in (run / "CartPole-v1" / "args.yml").read_text()  # the zoo's PPO hyperparameters
    model = PCPPO.load(run / "CartPole-v1.zip")
    assert type(model) is PCPPO and model.num_timesteps >= 2048
    assert rl_zoo3.utils.ALGOS["pcppo"] is PCPPO
    capsys.readouterr()
    assert zoo.main(["enjoy", *argv, "-n", "300", "--no-render"]) == 0
    out = capsys.readouterr().out
    assert "Loading logs/pcppo/CartPole-v1_1/CartPole-v1.zip" in out and "Mean reward" in out
    assert sys.argv[0] != "python -m proxrl.zoo enjoy"  # given back


def test_an_unknown_script_is_one_line(capsys):
    assert zoo.main(["plot"]) == 2
    assert capsys.readouterr().err.startswith("proxrl: error: usage: python -m proxrl.zoo train|enjoy")
