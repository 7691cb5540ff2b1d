"""Ray Tune backend for run sets (optional: ``pip install proxrl[ray]``).

Each unit becomes one Tune trial that runs the same resumable unit as the local backend, so
results land in the same run directories. ``address=None`` starts a local Ray instance (node
address 127.0.0.1 asked for, no dashboard; Ray 2.x may advertise the machine's address instead);
otherwise Ray joins the cluster at ``address`` (``HOST:PORT`` of its head node, as printed by
``ray start --head``, or ``auto``).

A trial whose node is lost (or whose worker dies) is retried by Tune up to ``max_failures`` times;
the retry runs the same unit, which resumes from the run's newest intact proxrl checkpoint (the run
directories must be on a file system every node shares). Each trial reports once, when its unit is
done, with the node it ran on and whether it was trained from scratch or resumed.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from proxrl.config import from_dict, to_dict
from proxrl.errors import ProxrlError
from proxrl.runsets.runset import Unit, _run_one

__all__ = ["run_units_ray"]


def _connect(ray: Any, address: str) -> None:
    """``ray.init(address=...)``; a cluster with token authentication (Ray's default for clusters it starts
    since 2.59) that this process has no token for is one line naming ``--ray-address`` and the fix."""
    auth_error = getattr(getattr(ray, "exceptions", None), "AuthenticationError", ())
    try:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    except auth_error as e:
        raise ProxrlError(
            f"--ray-address {address}: the Ray cluster uses token authentication and this process has no valid "
            "token: copy the output of `ray get-auth-token` on the head node to ~/.ray/auth_token here (or set "
            "RAY_AUTH_TOKEN / RAY_AUTH_TOKEN_PATH), as every node of the cluster needs it (docs/sweeps.md)"
        ) from e


def _trial(config: dict[str, Any]) -> dict[str, Any]:
    import ray

    u = config["unit"]
    unit = Unit(u["method"], u["seed"], from_dict(u["config"]))
    _, what, secs = _run_one(unit)
    node = ray.get_runtime_context().get_node_id()
    return {"status": what, "seconds": secs, "run_dir": unit.config.run_dir, "node_id": node}


def run_units_ray(
    units: Sequence[Unit], address: str | None = None, max_concurrent: int | None = None, max_failures: int = 3
) -> list:
    """Run ``units`` as Ray Tune trials (one CPU each); returns Tune's result grid.

    A trial that fails (its node lost, its worker killed) is retried up to ``max_failures`` times,
    resuming its run from the newest intact checkpoint."""
    try:
        import ray
        from ray import tune
    except ImportError as e:
        raise ImportError("the Ray backend needs Ray Tune: pip install 'proxrl[ray]'") from e
    specs = []
    for u in units:
        cfg = to_dict(u.config)
        cfg["run_dir"] = str(Path(u.config.run_dir).resolve())  # Tune runs trials in other folders
        specs.append({"method": u.method, "seed": u.seed, "config": cfg})
    started = not ray.is_initialized()
    if started:
        # Ray starts its services with subprocess.Popen(preexec_fn=...), which runs the at-fork hooks: JAX's
        # warns that os.fork() is unsafe in its multithreaded process. The child execs Ray's binary at once
        # (no JAX code runs in it), so the warning is a false alarm here and is silenced for this call only.
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
            if address:
                _connect(ray, address)
            else:
                ray.init(
                    _node_ip_address="127.0.0.1",
                    include_dashboard=False,
                    num_cpus=max_concurrent or os.cpu_count(),
                    log_to_driver=False,
                )
    try:
        storage = Path(specs[0]["config"]["run_dir"]).parent.parent / "ray" if specs else Path("ray")
        tuner = tune.Tuner(
            tune.with_resources(_trial, {"cpu": 1}),
            param_space={"unit": tune.grid_search(specs)},
            tune_config=tune.TuneConfig(max_concurrent_trials=max_concurrent),
            run_config=tune.RunConfig(
                storage_path=str(storage.resolve()),
                name="trials",
                verbose=0,
                failure_config=tune.FailureConfig(max_failures=max_failures),
            ),
        )
        grid = tuner.fit()
        errors = [r.error for r in grid if r.error]
        if errors:
            raise RuntimeError(f"{len(errors)} Ray trial(s) failed; first: {errors[0]}")
        return list(grid)
    finally:
        if started:
            ray.shutdown()
