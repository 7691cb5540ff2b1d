"""The faults of issue 21: stray temporary files, a full or read-only disk, a stop with no checkpoint,
a second signal, TensorBoard after a SIGKILL, a torn checkpointed row, hostile envs.

Tiny CartPole runs (2 envs x 32 steps), in this process except one SIGKILL."""

import csv
import errno
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import gymnasium as gym
import numpy as np
import pytest

import proxrl.checkpoint
import proxrl.logger
from proxrl import PPOConfig, TrainConfig, train
from proxrl.checkpoint import StorageError, checkpoint_files, load_checkpoint
from proxrl.cli import main
from proxrl.config import to_dict
from proxrl.envs import EnvError
from proxrl.logger import metric_key, read_tensorboard
from proxrl.loop import StopNow, StopOnSignal
from proxrl.train import resume

TIME = {"sps", "time"}


def _cfg(run_dir, iterations=4, **kw):
    base = dict(
        env="CartPole-v1",
        algo="ppo",
        total_steps=iterations * 2 * 32,
        num_envs=2,
        ppo=PPOConfig(num_steps=32, num_minibatches=2, num_epochs=1),
        run_dir=str(run_dir) if run_dir else None,
        progress=False,
        tensorboard=False,
        checkpoint_every=1,
    )
    return TrainConfig(**(base | kw))


def _rows(run_dir, time_columns=False):
    with open(run_dir / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if time_columns or k not in TIME} for r in csv.DictReader(fh)]


def _ckpt(run_dir, it):
    return run_dir / "checkpoints" / f"ckpt_{it:08d}.msgpack"


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """The rows of an uninterrupted 4-iteration run, to compare resumed runs with."""
    d = tmp_path_factory.mktemp("straight") / "run"
    train(_cfg(d))
    return _rows(d)


def _dead_pid():
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def _kill_at(it_at, sig=signal.SIGTERM, times=1):
    def callback(it, row):
        if it == it_at:
            for _ in range(times):
                os.kill(os.getpid(), sig)

    return callback


# --- stray temporary files


def test_resume_and_train_remove_temporary_files_of_dead_processes_only(tmp_path, straight):
    d = tmp_path / "run"
    train(_cfg(d), callback=_kill_at(1))  # interrupted at iteration 2
    dead, live = _dead_pid(), os.getppid()
    stale = [d / "checkpoints" / f".ckpt_00000003.msgpack.tmp-{dead}", d / f".metrics.csv.tmp-{dead}"]
    kept = d / "checkpoints" / f".ckpt_00000003.msgpack.tmp-{live}"  # a live process may be writing it
    for p in [*stale, kept]:
        p.write_bytes(b"\0" * 1000)
    with pytest.warns(UserWarning, match=r"removed 2 temporary file\(s\) left by a killed process"):
        resume(d)
    assert not any(p.exists() for p in stale) and kept.exists()
    assert _rows(d) == straight
    new = tmp_path / "new"
    new.mkdir()
    (new / f".config.json.tmp-{dead}").write_bytes(b"{")
    with pytest.warns(UserWarning, match="removed 1 temporary file"):
        train(_cfg(new, iterations=1))
    assert not (new / f".config.json.tmp-{dead}").exists()


# --- a full disk, a read-only one


class _FullDisk:
    """``open`` for a module: a file whose name starts with ``prefix`` gets half its bytes, then ENOSPC."""

    def __init__(self, prefix):
        self.prefix, self.partial = prefix, []

    def __call__(self, path, mode="r", *args, **kwargs):
        fh = open(path, mode, *args, **kwargs)  # noqa: SIM115
        return _HalfWritten(fh, self.partial) if os.path.basename(path).startswith(self.prefix) else fh


class _HalfWritten:
    def __init__(self, fh, partial):
        self.fh, self.partial = fh, partial

    def write(self, data):
        self.fh.write(data[: len(data) // 2])
        self.fh.flush()
        self.partial.append(os.path.getsize(self.fh.name))
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.fh.close()


def test_a_full_disk_during_a_checkpoint_write_keeps_the_previous_checkpoint(tmp_path, monkeypatch, straight):
    d = tmp_path / "run"
    full = _FullDisk(".ckpt_00000003")
    monkeypatch.setattr(proxrl.checkpoint, "open", full, raising=False)
    with pytest.raises(StorageError) as e:
        train(_cfg(d, keep_checkpoints=2))
    msg = str(e.value)
    assert f"cannot write {_ckpt(d, 3)}: No space left on device (ENOSPC)" in msg
    assert f"the last good checkpoint, {_ckpt(d, 2)} (iteration 2), is intact" in msg
    assert "free space on that disk" in msg and f"`proxrl resume {d}`" in msg and "\n" not in msg
    assert full.partial and full.partial[0] > 0  # a partial temporary file was on disk ...
    assert sorted(os.listdir(d / "checkpoints")) == ["ckpt_00000001.msgpack", "ckpt_00000002.msgpack"]  # ... not now
    assert load_checkpoint(_ckpt(d, 2))["meta"]["iteration"] == 2  # rotation deleted nothing
    monkeypatch.undo()  # space freed: resume in place
    resume(d)
    assert _rows(d) == straight


def test_resume_on_a_read_only_disk_is_one_line_saying_what_is_kept(tmp_path, monkeypatch, capsys):
    d = tmp_path / "run"
    train(_cfg(d), callback=_kill_at(1))
    before = (d / "metrics.csv").read_bytes()

    def read_only(path, mode="r", *args, **kwargs):
        if any(c in mode for c in "wax+"):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return open(path, mode, *args, **kwargs)  # noqa: SIM115

    monkeypatch.setattr(proxrl.checkpoint, "open", read_only, raising=False)
    monkeypatch.setattr(proxrl.logger, "open", read_only, raising=False)
    assert main(["resume", str(d)]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("proxrl: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert f"cannot write {d / 'metrics.csv'}: Read-only file system (EROFS)" in lines[0]
    assert f"the last good checkpoint, {_ckpt(d, 2)} (iteration 2), is intact; make the file system writable" in err
    assert (d / "metrics.csv").read_bytes() == before


def test_a_full_disk_under_tensorboard_is_one_error_in_the_training_thread(tmp_path, monkeypatch, capfd):
    d = tmp_path / "run"
    full = [False]

    def tb_open(path, mode="r", *args, **kwargs):
        fh = open(path, mode, *args, **kwargs)  # noqa: SIM115
        if "tfevents" not in os.path.basename(path):
            return fh

        class Full:
            def __getattr__(self, name):
                return getattr(fh, name)

            def flush(self):
                if full[0]:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                fh.flush()

        return Full()

    monkeypatch.setattr(proxrl.logger, "open", tb_open, raising=False)
    with pytest.raises(StorageError, match=r"tb/events.out.tfevents.*No space left.*checkpoint, .*ckpt_00000002"):
        train(_cfg(d, tensorboard=True), callback=lambda it, row: full.__setitem__(0, it == 1))
    err = capfd.readouterr().err
    assert "Exception in thread" not in err and "Traceback" not in err


def test_a_storage_error_before_any_checkpoint_says_how_to_start_again(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    e = OSError(errno.EROFS, os.strerror(errno.EROFS), str(d / "config.json"))
    assert proxrl.checkpoint.is_storage_error(e, [d]) and not proxrl.checkpoint.is_storage_error(e, [tmp_path / "x"])
    assert "nothing of the run had been written yet" in str(proxrl.checkpoint.storage_error(e, d))
    (d / "config.json").write_text("{}")
    msg = str(proxrl.checkpoint.storage_error(e, d))
    assert "no checkpoint had been written yet; make the file system writable" in msg
    assert f"then `proxrl resume {d}` starts the run over from iteration 0" in msg


# --- a stop where no checkpoint is written, and a run directory without one


def test_the_interrupted_message_is_true_without_a_checkpoint(monkeypatch, capsys):
    real = sys.modules["proxrl.train"].train
    monkeypatch.setattr(sys.modules["proxrl.train"], "train", lambda cfg, cb=None, **kw: real(cfg, _kill_at(0), **kw))
    args = ["train", "--no-save", "--env", "CartPole-v1", "--total-steps", "256", "--num-envs", "2"]
    assert main([*args, "--ppo.num-steps", "32", "--no-progress", "--no-tensorboard"]) == 130
    out = capsys.readouterr().out
    assert "interrupted at 64 steps; nothing was saved (--no-save)" in out and "checkpoint written" not in out


class _Crash(Exception):
    pass


def _crash_at(n):
    def callback(it, row):
        if it == n:
            raise _Crash

    return callback


def test_a_run_dir_without_a_checkpoint_is_started_over_by_resume(tmp_path, capsys, straight):
    d = tmp_path / "run"
    with pytest.raises(_Crash):  # dies like a SIGKILL, before its first checkpoint
        train(_cfg(d, checkpoint_every=50, checkpoint_seconds=0.0), callback=_crash_at(1))
    assert len(_rows(d)) == 2 and not checkpoint_files(d / "checkpoints")
    config = (d / "config.json").read_text()
    assert main(["resume", str(d)]) == 0
    out, err = capsys.readouterr()
    assert "no checkpoint, starting the run over from iteration 0" in out
    assert "has no checkpoint (the run stopped before its first one" in err and "(2 row(s)) was renamed to" in err
    assert _rows(d) == straight  # the same run as if it had never stopped
    assert len(list(d.glob("metrics.csv.replaced-*"))) == 1  # the old rows are set aside, not deleted
    assert (d / "config.json").read_text() == config  # the same run, with its run id
    assert load_checkpoint(_ckpt(d, 4))["meta"]["run_id"] in config


# --- a second signal


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_second_signal_stops_at_once_keeping_the_last_checkpoint(tmp_path, capfd, sig):
    d = tmp_path / "run"
    with pytest.raises(StopNow, match="the checkpoint of iteration 2 is kept"):
        train(_cfg(d, iterations=5, checkpoint_every=2, checkpoint_seconds=0.0), callback=_kill_at(2, sig, 2))
    assert [p.name for p in checkpoint_files(d / "checkpoints")] == ["ckpt_00000002.msgpack"]  # none of iteration 3
    err = capfd.readouterr().err
    name = signal.Signals(sig).name
    assert f"{name}: finishing the end of iteration 3, then a checkpoint; {name} again stops at once" in err
    assert f"second {name}: stopping at once" in err


def test_the_command_says_a_second_signal_stopped_it_in_one_line(tmp_path, monkeypatch, capsys):
    real = sys.modules["proxrl.train"].train
    monkeypatch.setattr(
        sys.modules["proxrl.train"], "train", lambda cfg, cb=None, **kw: real(cfg, _kill_at(1, times=2), **kw)
    )
    d = tmp_path / "run"
    args = ["train", "--run-dir", str(d), "--env", "CartPole-v1", "--total-steps", "256", "--num-envs", "2"]
    assert main([*args, "--ppo.num-steps", "32", "--checkpoint-every", "1", "--no-progress"]) == 130
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert (
        f"proxrl: second SIGTERM: stopped at once, without finishing the end of iteration 2; checkpoint written "
        f"in {d} (iteration 2): proxrl resume {d}" in err
    )


def test_a_second_signal_inside_a_long_compiled_call_ends_the_process(capfd):
    exits = []
    with StopOnSignal(grace=0.2, exit=exits.append) as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.requested
        with pytest.raises(StopNow):
            os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1.0)  # the main thread does not leave the block: as if inside a compiled call
    assert exits == [130]
    assert "exiting now (status 130)" in capfd.readouterr().err


# --- TensorBoard after a SIGKILL, and the checkpointed iteration's own row


def test_after_a_sigkill_and_resume_tensorboard_holds_every_row_of_metrics_csv(tmp_path):
    d = tmp_path / "run"
    cfg = _cfg(d, iterations=6, checkpoint_every=2, tensorboard=True)
    # killed right after the checkpoint of iteration 4: its rows were logged, nothing closed the event file
    code = textwrap.dedent(
        f"""
        import os
        from proxrl.config import from_dict
        from proxrl.train import train
        train(from_dict({to_dict(cfg)!r}), callback=lambda it, row: os.kill(os.getpid(), 9) if it == 3 else None)
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, check=False)
    assert proc.returncode == -9, proc.stderr.decode()[-2000:]
    assert load_checkpoint(checkpoint_files(d / "checkpoints")[-1])["meta"]["iteration"] == 4
    resume(d)
    rows = _rows(d, time_columns=True)
    tb = read_tensorboard(d / "tb")
    assert sorted(tb["iteration"]) == [int(r["global_step"]) for r in rows]
    for r in rows:  # every finite value of every row, at its step
        for col, cell in r.items():
            if col != "global_step" and cell and np.isfinite(float(cell)):
                assert np.float32(tb[metric_key(col)][int(r["global_step"])]) == np.float32(cell), (col, r)


def test_read_tensorboard_agrees_with_tensorboard(tmp_path):
    event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    w = proxrl.logger.EventWriter(tmp_path)
    for step in (64, 128, 192):
        w.add_scalars(step, {"a": step / 64, "b": -1.0})
    w.close()
    w = proxrl.logger.EventWriter(tmp_path, purge_step=129)  # a resume from step 128
    w.add_scalars(192, {"a": 30.0, "b": -3.0})
    w.close()
    acc = event_accumulator.EventAccumulator(str(tmp_path))
    acc.Reload()
    theirs = {tag: {e.step: e.value for e in acc.Scalars(tag)} for tag in acc.Tags()["scalars"]}
    assert (
        read_tensorboard(tmp_path) == theirs == {"a": {64: 1.0, 128: 2.0, 192: 30.0}, "b": {64: -1, 128: -1, 192: -3}}
    )


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 3-iteration run whose only checkpoint is of iteration 3, its last row."""
    d = tmp_path_factory.mktemp("finished") / "run"
    train(_cfg(d, iterations=3, checkpoint_every=3))
    return d


@pytest.mark.parametrize("damage", ["torn", "lost"])
def test_a_torn_or_lost_row_of_the_checkpointed_iteration_is_rewritten_from_the_checkpoint(finished, tmp_path, damage):
    d = tmp_path / "run"
    shutil.copytree(finished, d)
    path, before = d / "metrics.csv", (d / "metrics.csv").read_bytes()
    last = before.rstrip(b"\r\n").rfind(b"\n") + 1
    path.write_bytes(before[: last + 15] if damage == "torn" else before[:last])  # a kill / a power loss
    with pytest.warns(UserWarning, match="rewrote the row of iteration 3 from its checkpoint"):
        result = resume(d)
    assert path.read_bytes() == before
    assert [m["iteration"] for m in result.metrics] == [1, 2, 3]


# --- hostile envs


class _Hostile(gym.Env):
    """CartPole-like observations of shape (4,); after ``at`` steps it misbehaves as ``how`` says."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, how, at=5):
        self.how, self.at, self.t = how, at, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(4, np.float32), {}

    def step(self, action):
        self.t += 1
        obs = np.zeros(5 if self.how == "shape" and self.t >= self.at else 4, np.float32)
        if self.how == "4-tuple" and self.t >= self.at:
            return obs, 1.0, False, {}
        return obs, 1.0, False, False, {}


for _how in ("shape", "4-tuple"):
    gym.register(f"proxrl-test/Hostile-{_how}-v0", entry_point=lambda how=_how: _Hostile(how), max_episode_steps=50)


@pytest.mark.parametrize(
    ("how", "said"),
    [
        ("shape", r"returned an observation of shape \(5,\), but its observation space declares \(4,\)"),
        ("4-tuple", r"returned 4 values \(ndarray, float, bool, dict\); .*needs 5 .*4 is the old Gym API"),
    ],
)
def test_a_hostile_env_is_named_with_what_it_returned(how, said):
    env = f"proxrl-test/Hostile-{how}-v0"
    with pytest.raises(EnvError, match=rf"environment {env} \(env 0, step 5 of its episode\): step {said}"):
        train(_cfg(None, env=env))


def test_nonfinite_help_says_it_does_not_cover_env_values(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.replace("│", " ").split())
    assert "It covers the model's values only. A NaN/inf observation or reward from the environment always" in text
    assert "skipping an update cannot undo" in text
