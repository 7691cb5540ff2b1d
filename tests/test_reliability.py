"""Checkpoint integrity, fallback, run identity, signals at any moment, time-based checkpoints (issue #16)."""

import csv
import json
import os
import random
import shutil
import signal
import sys

import pytest

from proxrl import PPOConfig, TrainConfig, train
from proxrl.checkpoint import CheckpointError, CheckpointSchedule, latest_checkpoint, load_checkpoint
from proxrl.cli import main
from proxrl.rundir import CheckpointFallback
from proxrl.train import resume
from tests.test_resume import _hopper

TIME = {"sps", "time"}


def _rows(run_dir):
    with open(run_dir / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIME} for r in csv.DictReader(fh)]


def _ckpt(run_dir, it):
    return run_dir / "checkpoints" / f"ckpt_{it:08d}.msgpack"


def _tiny(run_dir, env="InvertedPendulum-v5", iterations=2, **kw):
    return TrainConfig(
        env=env,
        algo="ppo",
        total_steps=iterations * 2 * 64,
        num_envs=2,
        ppo=PPOConfig(num_steps=64, num_minibatches=2, num_epochs=1),
        run_dir=str(run_dir),
        progress=False,
        tensorboard=False,
        **kw,
    )


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 4-iteration Hopper run with the checkpoints of iterations 2, 3 and 4."""
    d = tmp_path_factory.mktemp("finished") / "run"
    train(_hopper(d))
    return d


def _copy(finished, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(finished, d)
    return d


def _flip_bits(path, n, rng):
    data = bytearray(path.read_bytes())
    for pos in rng.sample(range(len(data) * 8), n):
        data[pos // 8] ^= 1 << (pos % 8)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("trial", range(3))
def test_bit_flipped_checkpoint_is_named_corrupted(finished, tmp_path, trial):
    path = _copy(finished, tmp_path) / "checkpoints" / "ckpt_00000004.msgpack"
    _flip_bits(path, 8, random.Random(trial))
    with pytest.raises(CheckpointError, match="is corrupted") as e:
        load_checkpoint(path)
    assert e.value.kind == "corrupted"


DAMAGE = {
    "bit-flipped": lambda p: _flip_bits(p, 8, random.Random(7)),
    "truncated": lambda p: p.write_bytes(p.read_bytes()[:1000]),
    "empty": lambda p: p.write_bytes(b""),
    "garbage": lambda p: p.write_bytes(os.urandom(5000)),
    "pickle": lambda p: p.write_bytes(b"\x80\x04\x95\x10\x00\x00\x00\x00\x00\x00\x00}\x94\x8c\x01a\x94K\x01s."),
}
REASON = {
    "bit-flipped": "is corrupted",
    "truncated": "truncated",
    "empty": "empty",
    "garbage": "not a proxrl checkpoint",
    "pickle": "pickle",
}


@pytest.mark.parametrize("damage", [*DAMAGE, "stray newer file"])
def test_resume_falls_back_to_the_newest_intact_checkpoint(finished, tmp_path, damage):
    d = _copy(finished, tmp_path)
    before = _rows(d)
    if damage == "stray newer file":
        bad, reason, used = _ckpt(d, 99), "not a proxrl checkpoint", 4
        bad.write_bytes(b"not a checkpoint\n")
    else:
        bad, reason, used = _ckpt(d, 4), REASON[damage], 3
        DAMAGE[damage](bad)
    with pytest.warns(
        CheckpointFallback, match=rf"resuming from .*ckpt_0000000{used}.*skipped {bad.name} \(.*{reason}"
    ):
        result = resume(d)
    assert [m["iteration"] for m in result.metrics] == [1, 2, 3, 4]
    assert _rows(d) == before  # rows after iteration 3 dropped, then recomputed bit-identically
    aside = list((d / "checkpoints").glob(f"{bad.name}.corrupt-*"))
    assert len(aside) == 1  # never deleted: renamed aside
    if damage != "stray newer file":
        assert load_checkpoint(_ckpt(d, 4))["meta"]["iteration"] == 4


def test_resume_refuses_when_no_checkpoint_is_intact_and_renames_nothing(finished, tmp_path):
    d = _copy(finished, tmp_path)
    for it in (2, 3, 4):
        _ckpt(d, it).write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"no checkpoint is intact.*ckpt_00000004.msgpack \(.*empty"):
        resume(d)
    assert all(_ckpt(d, it).exists() for it in (2, 3, 4))


def test_explicit_checkpoint_from_the_cli_and_newer_ones_set_aside(finished, tmp_path, capsys):
    d = _copy(finished, tmp_path)
    before = _rows(d)
    assert main(["resume", str(d), "--checkpoint", str(_ckpt(d, 2))]) == 0
    assert "newer checkpoints were renamed aside" in capsys.readouterr().err
    assert _rows(d) == before
    assert len(list((d / "checkpoints").glob("ckpt_00000003.msgpack.superseded-*"))) == 1
    assert len(list((d / "checkpoints").glob("ckpt_00000004.msgpack.superseded-*"))) == 1


def test_a_damaged_explicit_checkpoint_is_an_error_not_a_fallback(finished, tmp_path, capsys):
    d = _copy(finished, tmp_path)
    _ckpt(d, 3).write_bytes(_ckpt(d, 3).read_bytes()[:-10])
    assert main(["resume", str(d), "--checkpoint", str(_ckpt(d, 3))]) == 2
    err = capsys.readouterr().err
    assert "ckpt_00000003.msgpack is truncated" in err and "Traceback" not in err


def test_foreign_checkpoint_is_refused_naming_both_runs(tmp_path):
    cartpole, pendulum = tmp_path / "cartpole", tmp_path / "pendulum"
    train(_tiny(cartpole, "CartPole-v1", iterations=1))
    train(_tiny(pendulum, iterations=1))
    ids = [json.loads((d / "config.json").read_text())["run_id"] for d in (cartpole, pendulum)]
    assert ids[0] != ids[1] and all(len(i) == 32 for i in ids)
    assert load_checkpoint(_ckpt(cartpole, 1))["meta"]["run_id"] == ids[0]
    shutil.copy(_ckpt(cartpole, 1), _ckpt(pendulum, 2))
    with pytest.raises(
        CheckpointError, match=rf"ckpt_00000002.msgpack belongs to run {ids[0]} \(CartPole-v1\).*run {ids[1]} "
    ) as e:
        resume(pendulum)
    assert e.value.kind == "foreign" and "InvertedPendulum-v5" in str(e.value)


def test_missing_config_json_is_refused_unless_a_checkpoint_is_named(finished, tmp_path):
    d = _copy(finished, tmp_path)
    saved = json.loads((d / "config.json").read_text())
    (d / "config.json").unlink()
    with pytest.raises(CheckpointError, match=r"config.json is missing.*--checkpoint .*ckpt_00000004.msgpack"):
        resume(d)
    with pytest.warns(CheckpointFallback, match="config.json was missing; rewritten from"):
        resume(d, checkpoint=_ckpt(d, 4))
    assert json.loads((d / "config.json").read_text())["run_id"] == saved["run_id"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_after_the_checkpoint_decision_still_checkpoints(tmp_path, sig):
    # the default checkpoint_every=50: iteration 2 is not due; the signal comes from the callback
    cfg = _tiny(tmp_path / "r", iterations=4, checkpoint_every=50)
    result = train(cfg, callback=lambda it, row: os.kill(os.getpid(), sig) if it == 1 else None)
    assert result.interrupted
    assert load_checkpoint(latest_checkpoint(tmp_path / "r" / "checkpoints"))["meta"]["iteration"] == 2
    assert [m["iteration"] for m in resume(tmp_path / "r").metrics] == [1, 2, 3, 4]


class _Crash(Exception):
    pass


def _crash_at(n, sleep_at=None):
    def callback(it, row):
        if it == sleep_at:
            import time

            time.sleep(1.1)
        if it == n:
            raise _Crash

    return callback


def test_time_based_checkpoints_leave_something_to_resume_in_a_short_run(tmp_path):
    assert 0 < TrainConfig().checkpoint_seconds <= 300  # the default interval is time-based as well
    cfg = _tiny(tmp_path / "r", iterations=5, checkpoint_every=50, checkpoint_seconds=1.0)
    with pytest.raises(_Crash):  # dies like a SIGKILL: no final checkpoint
        train(cfg, callback=_crash_at(3, sleep_at=1))
    assert load_checkpoint(latest_checkpoint(tmp_path / "r" / "checkpoints"))["meta"]["iteration"] == 3
    assert [m["iteration"] for m in resume(tmp_path / "r").metrics] == [1, 2, 3, 4, 5]


def test_checkpoint_schedule_by_count_time_end_and_signal():
    now = [0.0]
    s = CheckpointSchedule(every=50, seconds=120.0, clock=lambda: now[0])
    assert not s.due(1, final=False, stopping=False)
    assert s.due(50, final=False, stopping=False) and s.due(7, final=True, stopping=False)
    assert s.due(7, final=False, stopping=True)
    now[0] = 120.0
    assert s.due(8, final=False, stopping=False)
    s.done(8)
    assert not s.due(8, final=True, stopping=True)  # already written
    assert not s.due(9, final=False, stopping=False)
    assert not CheckpointSchedule(0, 0.0).due(100, final=False, stopping=False)


def test_checkpoint_schedule_counts_a_multiple_inside_a_call_of_several_iterations():
    """On the device several iterations end together: the call that holds iteration 50 checkpoints."""
    s = CheckpointSchedule(every=50, seconds=0.0)
    assert not s.due(48, final=False, stopping=False, span=8)  # iterations 41..48
    assert s.due(56, final=False, stopping=False, span=8)  # 49..56 holds 50
    assert not s.due(51, final=False, stopping=False)  # one iteration per call: exactly the multiples
    assert [i for i in range(1, 201) if s.due(i, False, False)] == [50, 100, 150, 200]


def test_no_checkpoint_message_says_what_the_run_dir_holds_and_how_to_start_again(tmp_path):
    # a run without any checkpoint file starts over (tests/test_faults.py); one whose only checkpoint is
    # damaged is refused with what the directory holds
    cfg = _tiny(tmp_path / "r", iterations=3, checkpoint_every=50, checkpoint_seconds=0.0)
    with pytest.raises(_Crash):
        train(cfg, callback=_crash_at(0))
    _ckpt(tmp_path / "r", 1).parent.mkdir(exist_ok=True)
    _ckpt(tmp_path / "r", 1).write_bytes(b"")
    with pytest.raises(CheckpointError) as e:
        resume(tmp_path / "r")
    msg = str(e.value)
    assert "no checkpoint is intact" in msg and "every 50 iterations" in msg
    assert "config.json (InvertedPendulum-v5, ppo), metrics.csv with 1 row(s), unusable checkpoints: " in msg
    assert "ckpt_00000001.msgpack (is empty (0 bytes))" in msg
    assert "Start the run again with the same `proxrl train` command and a new --run-dir" in msg
    assert "\n" not in msg


def test_a_group_of_seeds_falls_back_to_the_latest_iteration_every_seed_has_intact(tmp_path):
    cfg = _tiny(tmp_path / "g", iterations=3, num_seeds=2, checkpoint_every=1)
    train(cfg)
    before = [_rows(tmp_path / "g" / f"seed{s}") for s in (0, 1)]
    _flip_bits(_ckpt(tmp_path / "g" / "seed1", 3), 8, random.Random(1))
    with pytest.warns(CheckpointFallback, match=r"seed1/checkpoints/ckpt_00000002.*skipped ckpt_00000003.*corrupted"):
        result = resume(tmp_path / "g")
    assert [len(m.metrics) for m in result.members] == [3, 3]
    assert [_rows(tmp_path / "g" / f"seed{s}") for s in (0, 1)] == before


def test_cli_refuses_an_empty_resume_dir_and_a_non_positive_episode_count(finished, monkeypatch, capsys):
    # found by the CLI fuzz of bench/reliability.py: `proxrl resume ""` trained a default 1M-step run, and
    # `proxrl eval RUN --episodes 0` printed "return nan"
    def no_training(*args, **kwargs):
        raise AssertionError("a fresh training run started")

    monkeypatch.setattr(sys.modules["proxrl.train"], "train", no_training)
    assert main(["resume", ""]) == 2
    assert main(["eval", str(finished), "--episodes", "0"]) == 2
    err = capsys.readouterr().err
    assert "run_dir='' is invalid" in err and "episodes=0 is invalid: must be a positive integer" in err


def test_eval_loads_the_newest_intact_checkpoint_without_renaming(finished, tmp_path):
    from proxrl.train import load_run

    d = _copy(finished, tmp_path)
    _ckpt(d, 4).write_bytes(b"")
    with pytest.warns(UserWarning, match=r"using .*ckpt_00000003.msgpack, the newest intact checkpoint; skipped"):
        *_, meta = load_run(d)
    assert meta["iteration"] == 3 and _ckpt(d, 4).exists()
