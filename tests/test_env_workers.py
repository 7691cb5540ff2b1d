"""proxrl.env_workers: envs stepped in several processes give exactly what one process gives."""

import os
import signal

import numpy as np
import pytest

from proxrl import fast_mujoco as fm
from proxrl.env_workers import EnvWorkerError, ProcessVectorEnv
from proxrl.envs import make_vec_env
from proxrl.envstate import get_env_states, set_env_states
from proxrl.errors import ProxrlError
from proxrl.train import train
from tests.test_fast_mujoco import _compare


@pytest.mark.parametrize("env_id, kwargs", [("Hopper-v5", {"healthy_z_range": (0.9, float("inf"))}), ("Ant-v5", {})])
def test_three_processes_are_bit_identical_to_gymnasium(env_id, kwargs):
    # 5 envs in 3 processes: uneven slices (2 here, 1 and 2 in the workers); Gymnasium keyword
    # arguments (a tuple here) reach the workers' envs unchanged
    def make(env_id, n, **kw):
        return ProcessVectorEnv(env_id, n, 3, **kw)

    n_term, n_trunc = _compare(env_id, 300, n=5, scale=1.0, make=make, max_episode_steps=20, **kwargs)
    assert n_trunc > 0
    if env_id == "Hopper-v5":
        assert n_term > 0


def test_float64_actions_reach_the_workers_as_float64():
    # Gymnasium computes the control cost in the actions' dtype: float64 must stay float64
    a = np.random.default_rng(0).uniform(-1, 1, (4, 3)) / 3.0  # float64, not representable in float32
    rewards = {}
    for name, envs, actions in (
        ("one", fm.MujocoVectorEnv("Hopper-v5", 4), a),
        ("split", ProcessVectorEnv("Hopper-v5", 4, 2), a),
        ("float32", fm.MujocoVectorEnv("Hopper-v5", 4), a.astype(np.float32)),
    ):
        envs.reset(seed=1)
        rewards[name] = envs.step(actions)[1]
        envs.close()
    assert np.array_equal(rewards["one"], rewards["split"])
    assert not np.array_equal(rewards["split"][2:], rewards["float32"][2:])  # a cast would show


def test_env_states_of_every_process_are_captured_and_restored():
    envs = ProcessVectorEnv("Hopper-v5", 4, 2)
    envs.reset(seed=3)
    a = np.full((4, 3), 0.3, np.float32)
    for _ in range(25):
        envs.step(a)
    states = get_env_states(envs)
    assert states is not None and len(states) == 4
    first = [envs.step(a) for _ in range(40)]
    set_env_states(envs, states)
    again = [envs.step(a) for _ in range(40)]
    for x, y in zip(first, again, strict=True):
        for k in range(4):
            assert np.array_equal(x[k], y[k])
    assert states[2] != states[0]  # the workers' envs are in it, not copies of env 0
    envs.close()


def test_a_dead_worker_is_named_and_close_still_works():
    envs = ProcessVectorEnv("Hopper-v5", 4, 2)
    envs.reset(seed=0)
    os.kill(envs.workers[0].proc.pid, signal.SIGKILL)
    envs.workers[0].proc.wait()
    with pytest.raises(EnvWorkerError, match="env worker for envs 2-3 of Hopper-v5 exited"):
        envs.step(np.zeros((4, 3), np.float32))
    envs.close()
    envs.close()


def test_an_error_in_a_worker_comes_back_with_its_traceback():
    envs = ProcessVectorEnv("Hopper-v5", 4, 2)
    envs.reset(seed=0)
    with pytest.raises(EnvWorkerError, match="envs 2-3 of Hopper-v5 failed: KeyError") as info:
        envs.set_env_states(get_env_states(envs)[:2] + [{}, {}])  # the workers' states without their fields
    envs.close()
    err = info.value
    assert isinstance(err, ProxrlError)  # so `proxrl` prints it as one line, exit 2
    assert "\n" not in str(err) and "--debug" in str(err)
    assert "Traceback (most recent call last)" in err.worker_traceback
    assert any("Traceback" in note for note in err.__notes__)  # shown by --debug's traceback


def test_a_failed_step_leaves_no_answer_behind():
    envs = ProcessVectorEnv("Hopper-v5", 4, 2)
    envs.reset(seed=0)
    a = np.zeros((4, 3), np.float32)
    step = envs.local.step

    def fail(actions):
        raise FloatingPointError("the local half failed")

    envs.local.step = fail
    with pytest.raises(FloatingPointError, match="local half"):
        envs.step(a)  # the worker stepped anyway; its answer must be read
    envs.local.step = step
    envs.step(a)
    states = get_env_states(envs)  # a pickled reply: a stale step answer in the socket would break it
    assert [s["elapsed_steps"] for s in states] == [1, 1, 2, 2]
    envs.close()


def test_an_abandoned_step_answer_is_dropped_before_the_next_request():
    # e.g. a KeyboardInterrupt between sending a step and reading its answer
    envs = ProcessVectorEnv("Hopper-v5", 4, 2)
    envs.reset(seed=0)
    a = np.zeros((4, 3), np.float32)
    envs.workers[0].start_step(a[2:], a.dtype.str.encode())  # never finished
    out = envs.step(a)
    assert out[0].shape == (4, 11)
    assert [s["elapsed_steps"] for s in get_env_states(envs)] == [1, 1, 2, 2]
    envs.close()


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match=r"processes must be in \[2, num_envs=2\], got 3"):
        ProcessVectorEnv("Hopper-v5", 2, 3)
    with pytest.raises(ValueError, match="has no fast vector step"):
        ProcessVectorEnv("Pendulum-v1", 4, 2)


def test_workers_exit_when_closed_or_collected():
    envs = ProcessVectorEnv("Hopper-v5", 4, 2)
    proc = envs.workers[0].proc
    envs.close()
    assert proc.poll() == 0
    envs = make_vec_env("Hopper-v5", 4, processes=2)
    assert isinstance(envs, ProcessVectorEnv)
    proc = envs.workers[0].proc
    del envs
    import gc

    gc.collect()
    assert proc.wait(timeout=10) == 0


@pytest.mark.slow
def test_interrupt_and_resume_with_env_processes_is_bit_identical(tmp_path):
    import jax

    from proxrl.checkpoint import latest_checkpoint, load_checkpoint
    from proxrl.train import resume
    from tests.test_resume import _hopper, _rows, _run_script

    straight = train(_hopper(tmp_path / "straight", "pc-ppo", env_processes=1))
    cfg = _hopper(tmp_path / "split", "pc-ppo", env_processes=2)
    # a fresh process trains 2 of the 4 iterations with its envs in 2 processes, then SIGTERM stops it
    proc = _run_script(
        cfg, "train(cfg, callback=lambda it, row: os.kill(os.getpid(), signal.SIGTERM) if it == 1 else None)"
    )
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err.decode()
    assert load_checkpoint(latest_checkpoint(tmp_path / "split" / "checkpoints"))["meta"]["iteration"] == 2
    resumed = resume(tmp_path / "split")
    assert _rows(tmp_path / "split") == _rows(tmp_path / "straight")
    for x, y in zip(jax.tree.leaves(straight.learner), jax.tree.leaves(resumed.learner), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_auto_env_processes_resolves_for_a_lone_run_and_to_1_in_a_run_set(monkeypatch):
    import json

    from proxrl import TrainConfig
    from proxrl import env_workers as ew
    from proxrl.env_backends import env_backend
    from proxrl.plan import resolve
    from proxrl.runsets.runset import _same_run

    def auto(cfg):
        return env_backend(cfg.env_backend).processes(cfg)

    monkeypatch.delenv(ew.AUTO_ENV, raising=False)
    monkeypatch.setattr(ew, "_cores", lambda: 2)
    cfg = TrainConfig(total_steps=2048)
    assert cfg.env_processes == "auto"
    assert auto(cfg)[0] == 2
    assert resolve(cfg).config.env_processes == 2 == resolve(cfg).processes
    assert resolve(TrainConfig(total_steps=2048, env_processes=3)).config.env_processes == 3  # a number is kept
    for other in (
        TrainConfig(env="Pendulum-v1"),
        TrainConfig(env_backend="gymnasium-sync"),
        TrainConfig(env_kwargs={"healthy_reward": 2.0}),
        TrainConfig(num_envs=1),
    ):
        assert auto(other)[0] == 1, other
    assert auto(TrainConfig(num_envs=1, num_seeds=2))[0] == 2  # 2 envs in all
    monkeypatch.setattr(ew, "_cores", lambda: 1)
    assert auto(cfg) == (1, "this process may use 1 core")
    monkeypatch.setattr(ew, "_cores", lambda: 2)
    monkeypatch.setenv(ew.AUTO_ENV, "1")  # what proxrl reproduce / sweep set for their runs
    assert auto(cfg)[0] == 1
    monkeypatch.setenv(ew.AUTO_ENV, "x")
    with pytest.raises(ValueError, match="PROXRL_AUTO_ENV_PROCESSES='x'"):
        auto(cfg)
    # a finished run recorded with the number it used is the same run as its "auto" config
    saved = json.loads(json.dumps(__import__("proxrl.config").config.to_dict(TrainConfig(env_processes=2))))
    assert _same_run(saved, TrainConfig())


def test_config_json_records_the_env_processes_used(tmp_path, monkeypatch):
    import json

    from proxrl import PPOConfig, TrainConfig
    from proxrl import env_workers as ew

    monkeypatch.delenv(ew.AUTO_ENV, raising=False)
    monkeypatch.setattr(ew, "_cores", lambda: 2)
    cfg = TrainConfig(
        env="Hopper-v5",
        algo="ppo",
        total_steps=2 * 64,
        num_envs=2,
        ppo=PPOConfig(num_steps=64, num_minibatches=2, num_epochs=1),
        run_dir=str(tmp_path / "run"),
        progress=False,
        tensorboard=False,
    )
    result = train(cfg)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["config"]["env_processes"] == 2
    assert result.config.env_processes == 2


def test_moving_the_workers_envs_here_and_back_mid_episode_is_bit_identical():
    # at step 100 every env moves into this process, at step 200 the workers' envs go back to them
    # (states copied both ways): every output of the 300 steps equals SyncVectorEnv's
    class Moving(ProcessVectorEnv):
        steps = 0

        def step(self, actions):
            out = super().step(actions)
            self.steps += 1
            if self.steps == 100:
                procs = [w.proc for w in self.workers]
                assert self.move_here() and self.moved_here and not self.workers and len(self.envs) == 5
                assert all(p.poll() is None for p in procs)  # idle, not closed
            if self.steps == 200:
                assert self.move_back() and len(self.workers) == 2 and len(self.envs) == 2
                assert not self.move_back()  # nothing idle now
            return out

    made = []

    def make(e, n, **k):
        made.append(Moving(e, n, 3, **k))
        return made[-1]

    n_term, n_trunc = _compare("Hopper-v5", 300, n=5, scale=1.0, make=make, max_episode_steps=20)
    assert n_term > 0 and n_trunc > 0
    assert (made[0].moves_here, made[0].moves_back) == (1, 1)
    procs = [w.proc for w in made[0].workers]
    made[0].close()
    assert all(p.wait(timeout=10) == 0 for p in procs)


def test_starved_workers_are_relieved_with_a_warning_and_tried_again(monkeypatch):
    import proxrl.env_workers as ew

    monkeypatch.setattr(ew, "WATCH_STEPS", 4)
    monkeypatch.setattr(ew, "RETRY_WINDOWS", 3)
    monkeypatch.setattr(ew, "RETRY_MAX_WINDOWS", 6)
    envs = ProcessVectorEnv("Hopper-v5", 4, 2)
    envs.reset(seed=0)
    a = np.zeros((4, 3), np.float32)

    def windows(n: int, starved: bool) -> None:  # n windows of steps timed as starved or healthy
        for _ in range(n * ew.WATCH_STEPS):
            envs._check_starved(1e-3, 5e-3 if starved else 1e-4)

    def steps_until_back() -> int:
        n = 0
        while not envs.workers:
            envs.step(a)  # every env here
            n += 1
        return n

    windows(3, starved=False)
    windows(1, starved=True)  # one starved window, then a healthy one: the count starts over
    windows(1, starved=False)
    assert envs.workers and not envs.moved_here
    with pytest.warns(RuntimeWarning, match="got no core of its own.*back after 12 vector steps"):
        windows(2, starved=True)
    assert envs.moved_here and not envs.workers and envs.moves_here == 1
    assert steps_until_back() == 3 * 4 and envs.moves_back == 1
    # starved again at once: the wait doubles (3 -> 6 windows), then stays at the cap
    for expected in (6 * 4, 6 * 4):
        windows(2, starved=True)
        assert not envs.workers
        assert steps_until_back() == expected
    # healthy for longer than RETRY_WINDOWS windows after the move back: the wait starts over
    windows(4, starved=False)
    windows(2, starved=True)
    assert steps_until_back() == 3 * 4 and (envs.moves_here, envs.moves_back) == (4, 4)
    envs.close()
    off = ProcessVectorEnv("Hopper-v5", 4, 2, fallback=False)
    off.reset(seed=0)
    for _ in range(40):
        off.step(a)
    assert off.workers and not off._watched
    off.close()


def test_training_whose_workers_are_relieved_and_tried_again_is_bit_identical(tmp_path, monkeypatch):
    # every window of 4 steps is timed as starved: the envs move here and back again and again while
    # PC-PPO trains (4 iterations of 64 steps); the metrics and parameters equal a run in one process
    import jax

    import proxrl.env_workers as ew
    from tests.test_resume import _hopper, _rows

    monkeypatch.setattr(ew, "WATCH_STEPS", 4)
    monkeypatch.setattr(ew, "RETRY_WINDOWS", 2)
    made = []
    starved = ew.ProcessVectorEnv._check_starved

    def always_starved(self, local_s, wait_s):
        if self not in made:
            made.append(self)
        starved(self, 1e-3, 5e-3)

    monkeypatch.setattr(ew.ProcessVectorEnv, "_check_starved", always_starved)
    one = train(_hopper(tmp_path / "one", "pc-ppo", env_processes=1))
    with pytest.warns(RuntimeWarning, match="got no core of its own"):
        moving = train(_hopper(tmp_path / "moving", "pc-ppo", env_processes=2))
    # here at step 8, back at 16, then waits of 4, 8 and 16 windows: here 5 times, back 4 times
    assert len(made) == 1 and (made[0].moves_here, made[0].moves_back) == (5, 4)
    assert _rows(tmp_path / "moving") == _rows(tmp_path / "one")
    for x, y in zip(jax.tree.leaves(one.learner), jax.tree.leaves(moving.learner), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
