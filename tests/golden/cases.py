"""Golden runs: short trainings whose final parameters and metrics are recorded.

``python -m tests.golden.cases --record`` writes ``tests/golden/golden.json`` (per case: the parameters'
SHA-256 digest and every metric's ``repr``; the recording machine's CPU and releases) and
``tests/golden/params.npz`` (the parameters themselves, float32, read with ``allow_pickle=False``) from the
code as it is. ``tests/test_golden.py`` reruns every case: bit for bit on the machine that recorded them,
within float32 rounding elsewhere. They were recorded before the 0.2 refactor (the trainer rebuilt on the
public proximity core), so every committed number in ``results/`` stays valid as long as it passes.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

GOLDEN = Path(__file__).with_name("golden.json")
PARAMS = Path(__file__).with_name("params.npz")
TIMING = ("charts/sps", "charts/time")


def _cfg(**kw: Any) -> Any:
    from proxrl import ConstraintConfig, PPOConfig, TrainConfig
    from proxrl.config import A2CConfig

    ppo = kw.pop("ppo", {})
    prox = kw.pop("proximity", None)
    algo = kw.pop("algo", "ppo")
    base = dict(env="Hopper-v5", algo=algo, total_steps=3 * 2 * 64, num_envs=2, progress=False, tensorboard=False)
    if algo.endswith("a2c"):  # recorded with proxrl 0.1, whose A2C read --ppo.*: the same values, now a2c.*
        base["a2c"] = A2CConfig(num_steps=64, **ppo)
    else:
        base["ppo"] = PPOConfig(num_steps=64, num_minibatches=4, num_epochs=2, **ppo)
    if prox is not None:
        base["proximity"] = ConstraintConfig(**prox) if isinstance(prox, dict) else prox
    base.update(kw)
    return TrainConfig(**base)


def _cases() -> dict[str, Callable[[], Any]]:
    from proxrl import ConstraintConfig, ExactConfig

    return {
        "ppo_hopper": lambda: _cfg(),
        "pcppo_fast_hopper": lambda: _cfg(algo="pc-ppo", proximity=dict(k=0.5, decay=0.9)),
        "pcppo_exact_hopper": lambda: _cfg(
            algo="pc-ppo", proximity=dict(k=0.5, decay=0.9), update="exact", exact=ExactConfig(noise=0.01)
        ),
        "pcppo_exact_sgd": lambda: _cfg(
            algo="pc-ppo",
            ppo=dict(optimizer="sgd", learning_rate=0.01),
            proximity=dict(statistic="mean_action", k=1.0),
            update="exact",
        ),
        "pcppo_multi_constraint": lambda: _cfg(
            algo="pc-ppo",
            ppo=dict(optimizer="rmsprop"),
            proximity=dict(statistic="entropy", anchor="ema_statistic", k=0.2, magnitude="adaptive", target=1e-4),
            extra_constraints=(
                ConstraintConfig(statistic="distribution", distance="kl", anchor="previous", anchor_every="iteration"),
                ConstraintConfig(statistic="log_std", distance="huber", k=0.3, magnitude="linear", k_final=0.0),
                ConstraintConfig(statistic="value", distance="absolute", k=0.05, magnitude="exponential", k_decay=0.5),
            ),
        ),
        "a2c_hopper": lambda: _cfg(algo="a2c", ppo=dict(optimizer="rmsprop", learning_rate=7e-4)),
        "pca2c_hopper": lambda: _cfg(algo="pc-a2c", proximity=dict(k=0.1)),
        "pcppo_cartpole": lambda: _cfg(
            env="CartPole-v1", algo="pc-ppo", proximity=dict(statistic="distribution", distance="kl", k=0.1)
        ),
        "pcppo_state_std_ent_bonus": lambda: _cfg(
            env="InvertedPendulum-v5",
            algo="pc-ppo",
            ppo=dict(ent_coef=0.01, anneal_lr=False),
            policy=__import__("proxrl").PolicyConfig(state_dependent_std=True, hidden_sizes=(16,)),
            proximity=dict(statistic="std", distance="inverse_huber", k=0.1),
        ),
        "pcppo_two_seeds": lambda: _cfg(algo="pc-ppo", num_seeds=2, seed=3, proximity=dict(k=0.5, decay=0.9)),
    }


def _digest(tree: Any) -> str:
    h = hashlib.sha256()
    for leaf in jax.tree.leaves(tree):
        a = np.ascontiguousarray(np.asarray(leaf))
        h.update(str((a.dtype, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _leaves(tree: Any) -> list[np.ndarray]:
    return [np.array(leaf) for leaf in jax.tree.leaves(tree)]


def fingerprint() -> dict[str, Any]:
    """What the float bits of a golden run depend on: the CPU (:func:`proxrl.provenance.machine`, XLA_FLAGS
    included) and the releases (:func:`proxrl.loop.versions`, proxrl's own version left out)."""
    from proxrl.loop import versions
    from proxrl.provenance import machine

    return {"machine": machine(), "versions": {k: v for k, v in versions().items() if k != "proxrl"}}


def recorded_arrays(name: str) -> list[list[np.ndarray]]:
    """The recorded parameters of case ``name``: one list of leaves per member."""
    with np.load(PARAMS, allow_pickle=False) as z:
        members = sorted({int(k.split("/")[1]) for k in z.files if k.split("/")[0] == name})
        return [
            [
                z[k]
                for k in sorted(
                    (k for k in z.files if k.startswith(f"{name}/{m}/")), key=lambda k: int(k.split("/")[2])
                )
            ]
            for m in members
        ]


def _rows(metrics: list[dict[str, float]]) -> list[dict[str, str]]:
    return [{k: repr(float(v)) for k, v in sorted(r.items()) if k not in TIMING} for r in metrics]


def run_case(name: str) -> dict[str, Any]:
    """Train case ``name``; its parameters' digest and metric rows (repr of each float)."""
    from proxrl import train

    r = train(_cases()[name]())
    members = r.members or [r]
    return {
        "params": [_digest(m.params) for m in members],
        "metrics": [_rows(m.metrics) for m in members],
        "arrays": [_leaves(m.params) for m in members],
    }


def run_resume_case() -> dict[str, Any]:
    """4 iterations straight, and 2 + resume from the checkpoint of iteration 2: both digests."""
    from proxrl import train
    from proxrl.train import resume

    tmp = Path(tempfile.mkdtemp())
    try:
        cfg = _cfg(algo="pc-ppo", total_steps=4 * 2 * 64, proximity=dict(k=0.5, decay=0.9), checkpoint_every=2)
        straight = train(cfg.__class__(**{**cfg.__dict__, "run_dir": str(tmp / "a")}))
        train(cfg.__class__(**{**cfg.__dict__, "run_dir": str(tmp / "b")}))
        ckpts = sorted((tmp / "b" / "checkpoints").glob("ckpt_*.msgpack"))
        ckpts[-1].unlink()  # back to the checkpoint of iteration 2, as after a kill
        resumed = resume(tmp / "b")
        return {
            "params": [_digest(straight.params), _digest(resumed.params)],
            "metrics": [_rows(resumed.metrics)],
            "arrays": [_leaves(straight.params), _leaves(resumed.params)],
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def names() -> list[str]:
    """The golden cases, ``resume`` last."""
    return [*_cases(), "resume"]


def run(name: str) -> dict[str, Any]:
    return run_resume_case() if name == "resume" else run_case(name)


def main(argv: list[str]) -> None:
    if "--record" not in argv:
        raise SystemExit("usage: python -m tests.golden.cases --record")
    out = {n: run(n) for n in names()}
    arrays = {
        f"{n}/{m}/{j}": a
        for n, v in out.items()
        for m, leaves in enumerate(v.pop("arrays"))
        for j, a in enumerate(leaves)
    }
    for n, v in out.items():
        finite = all(math.isfinite(float(x)) for rows in v["metrics"] for r in rows for x in r.values())
        print(n, v["params"][0][:12], len(v["metrics"][0]), "rows", "finite" if finite else "NON-FINITE")
    GOLDEN.write_text(json.dumps({**out, "_recorded_on": fingerprint()}, indent=1, sort_keys=True) + "\n")
    np.savez_compressed(PARAMS, **arrays)


if __name__ == "__main__":
    main(sys.argv[1:])
