"""A sweep through ``--ray-address`` on a real two-node Ray cluster survives losing a node (issue #16).

Two nodes are started on this machine with ``ray start --head`` and ``ray start --address`` (one
CPU each, the second with its own ``node2`` resource); a 2-trial sweep (PPO and PC-PPO, one seed: one
trial on each node at once; the 4 trials it had before tested nothing more and took longer) joins them with
``proxrl sweep --backend ray --ray-address``. Once a trial running on the second node has written
checkpoints, every process of that node (raylet, workers, the trial's training process) is
SIGKILLed at once, as when a machine is lost. The sweep must still finish with every trial's
result, the lost trial resumed from its proxrl checkpoint (not restarted), and nothing reported
twice. Each node's processes are found by a marker in their environment, so only the processes
this test started are ever killed.
"""

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import pytest

pytest.importorskip("ray.tune")

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]  # one Ray instance at a time (conftest.py)

ROOT = Path(__file__).resolve().parent.parent
RAY = Path(sys.executable).with_name("ray")
ITERATIONS = 12
SPEC = f"""
name = "cluster"
seeds = [0]

[base]
env = "InvertedPendulum-v5"
total_steps = {ITERATIONS * 2 * 256}
num_envs = 2
checkpoint_every = 1
"ppo.num_steps" = 256
"ppo.num_minibatches" = 4
"ppo.num_epochs" = 1

[grid]
algo = ["ppo", "pc-ppo"]
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pids_marked(marker: str) -> list[int]:
    """Processes (of this user) whose environment holds PROXRL_RAY_NODE=<marker>."""
    want = f"PROXRL_RAY_NODE={marker}".encode()
    out = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            if want in (p / "environ").read_bytes().split(b"\0"):
                out.append(int(p.name))
        except OSError:
            continue
    return out


def _cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:
        return []


def _kill(pids: list[int]) -> None:
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def _start_head(args: list, env: dict, marker: str) -> int:
    """``ray start --head`` on a free port; the port. Retried up to 3 times, after killing what a failed try
    left (another process may take one of the ports Ray opens between our choice and its bind); a last
    failure shows Ray's own output."""
    tail = ""
    for _ in range(3):
        port = _free_port()
        cmd = [RAY, "start", "--head", f"--port={port}", *args]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180)
        if out.returncode == 0:
            return port
        _kill(_pids_marked(marker))
        tail = f"({out.returncode}):\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}"
    raise RuntimeError(f"ray start --head failed 3 times; the last {tail}")


@pytest.fixture
def cluster():
    if not RAY.exists() or not sys.platform.startswith("linux"):
        pytest.skip("needs the ray command and Linux /proc")
    tag = uuid.uuid4().hex[:8]
    temp = Path(tempfile.mkdtemp(prefix="pxr", dir="/tmp"))  # Ray's socket paths must stay short
    env = os.environ | {
        "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
        "RAY_USAGE_STATS_ENABLED": "0",
        # Ray >= 2.59 turns token authentication on for the clusters `ray start --head` makes: every node and
        # the driver get the same token, as docs/sweeps.md tells a user to do
        "RAY_AUTH_TOKEN": secrets.token_hex(32),
        "RAY_health_check_period_ms": "1000",
        "RAY_health_check_timeout_ms": "2000",
        "RAY_health_check_failure_threshold": "5",
    }
    common = ["--node-ip-address=127.0.0.1", "--num-cpus=1", "--object-store-memory=80000000", "--disable-usage-stats"]
    try:
        head = {"PROXRL_RAY_NODE": f"head-{tag}"}
        port = _start_head(["--include-dashboard=false", f"--temp-dir={temp}", *common], env | head, f"head-{tag}")
        subprocess.run(
            [RAY, "start", f"--address=127.0.0.1:{port}", '--resources={"node2": 1}', *common],
            env=env | {"PROXRL_RAY_NODE": f"node2-{tag}"},
            check=True,
            capture_output=True,
            timeout=180,
        )
        yield {"address": f"127.0.0.1:{port}", "tag": tag, "env": env}
    finally:
        _kill(_pids_marked(f"node2-{tag}") + _pids_marked(f"head-{tag}"))
        shutil.rmtree(temp, ignore_errors=True)


def _iterations(run_dir: Path) -> list[int]:
    with open(run_dir / "metrics.csv") as fh:
        header = fh.readline().rstrip("\n").split(",")
        col = header.index("iteration")
        return [int(line.split(",")[col]) for line in fh if line.strip()]


def _trainer_on(tag: str) -> tuple[Path, int] | None:
    """(run dir, newest checkpoint iteration) of a training process of node ``tag`` with >= 2 checkpoints."""
    for pid in _pids_marked(tag):
        cmd = _cmdline(pid)
        if "proxrl.runsets.runset" not in cmd:
            continue
        try:
            run_dir = Path(
                json.loads(Path(cmd[cmd.index("proxrl.runsets.runset") + 1]).read_text())["config"]["run_dir"]
            )
        except (OSError, ValueError, KeyError, IndexError):
            continue
        its = sorted(int(p.name[5:13]) for p in (run_dir / "checkpoints").glob("ckpt_*.msgpack"))
        if its and its[-1] >= 2 and its[-1] < ITERATIONS - 2:
            return run_dir, its[-1]
    return None


def test_a_sweep_through_ray_address_survives_losing_a_node(cluster, tmp_path):
    spec = tmp_path / "cluster.toml"
    spec.write_text(SPEC)
    out = tmp_path / "sweep"
    log = open(tmp_path / "sweep.log", "w")  # noqa: SIM115 - closed below
    cmd = [sys.executable, "-m", "proxrl.cli", "sweep", str(spec), "--out", str(out), "--backend", "ray"]
    driver = subprocess.Popen([*cmd, "--ray-address", cluster["address"]], env=cluster["env"], stdout=log, stderr=log)
    try:
        victim, deadline = None, time.monotonic() + 400
        while victim is None and driver.poll() is None and time.monotonic() < deadline:
            victim = _trainer_on(f"node2-{cluster['tag']}")
            time.sleep(0.1)
        assert victim is not None, "no trial ran on the second node long enough to be interrupted"
        run_dir, at_kill = victim
        _kill(_pids_marked(f"node2-{cluster['tag']}"))  # the node is lost: raylet, workers, trainers at once
        rc = driver.wait(timeout=600)
    finally:
        if driver.poll() is None:
            driver.kill()
        log.close()
    text = (tmp_path / "sweep.log").read_text()
    assert rc == 0, text[-3000:]
    assert "sweep done" in text
    manifest = json.loads((out / "sweep.json").read_text())
    assert len(manifest["trials"]) == 2
    for t in manifest["trials"]:  # every trial's result, each iteration once
        assert _iterations(Path(t["run_dir"])) == list(range(1, ITERATIONS + 1)), t["run_dir"]
    assert not list((out / "trials").glob("*.replaced-*"))  # nothing restarted from scratch
    results = [
        json.loads(line)
        for f in (out / "ray" / "trials").glob("*/result.json")
        for line in f.read_text().splitlines()
        if line.strip()
    ]
    assert sorted(r["run_dir"] for r in results) == sorted(t["run_dir"] for t in manifest["trials"])  # once each
    lost = next(r for r in results if Path(r["run_dir"]) == run_dir)
    assert lost["status"] == "resumed", (lost, at_kill)
    others = {r["status"] for r in results if Path(r["run_dir"]) != run_dir}
    assert others <= {"trained", "resumed"}
    print(  # the figures of docs/sweeps.md (pytest -s)
        f"\nnode 2 lost with {run_dir.name} at its checkpoint {at_kill}/{ITERATIONS}; {len(results)} results, one per "
        f"trial: " + ", ".join(f"{Path(r['run_dir']).name} {r['status']} on node {r['node_id'][:6]}" for r in results)
    )


def test_a_cluster_that_wants_a_token_is_one_line_naming_the_fix():
    """Ray >= 2.59 clusters use token authentication: a driver without the token gets proxrl's one-line error."""
    import types

    from proxrl.errors import ProxrlError
    from proxrl.runsets.ray_backend import _connect

    class AuthenticationError(Exception):
        pass

    def init(**kwargs):
        raise AuthenticationError("InvalidAuthToken: Authentication token is missing or incorrect")

    fake = types.SimpleNamespace(init=init, exceptions=types.SimpleNamespace(AuthenticationError=AuthenticationError))
    with pytest.raises(ProxrlError, match=r"--ray-address 10\.0\.0\.1:6379: .*token.*ray get-auth-token"):
        _connect(fake, "10.0.0.1:6379")
    other = types.SimpleNamespace(init=lambda **kw: (_ for _ in ()).throw(ConnectionError("refused")), exceptions=None)
    with pytest.raises(ConnectionError):  # any other failure stays Ray's own
        _connect(other, "10.0.0.1:6379")
