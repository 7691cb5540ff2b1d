"""Probe: do 2 Python threads step 8 Gymnasium Hopper-v5 envs faster than one? (docs/performance.md)

    .venv/bin/python bench/threads_probe.py

MuJoCo's ``mj_step`` releases the GIL, so two threads could step two halves of the envs at once;
the rest of Gymnasium's step (observation, reward, wrappers) holds it. Measures, in steps/s:

* the bare physics (``mj_step`` x frame_skip) of 8 envs, one thread vs two threads given long
  chunks of work (the best case for threads);
* Gymnasium's full ``env.step`` as a vector env would do it: one persistent worker thread steps
  envs 4-7 while the main thread steps envs 0-3, once per vector step, at the default and at a
  shorter GIL switch interval.
"""

from __future__ import annotations

import sys
import threading
import time

import gymnasium as gym
import mujoco
import numpy as np

N = 400
envs = [gym.make("Hopper-v5") for _ in range(8)]
for i, e in enumerate(envs):
    e.reset(seed=i)
action = np.zeros(3)


def physics(es: list, n: int) -> None:
    for _ in range(n):
        for e in es:
            u = e.unwrapped
            mujoco.mj_step(u.model, u.data, nstep=u.frame_skip)


def step(es: list) -> None:
    for e in es:
        _, _, terminated, truncated, _ = e.step(action)
        if terminated or truncated:
            e.reset()


def rate(f) -> float:
    t = time.perf_counter()
    f()
    return N * 8 / (time.perf_counter() - t)


one = rate(lambda: physics(envs, N))
workers = [threading.Thread(target=physics, args=(envs[:4], N)), threading.Thread(target=physics, args=(envs[4:], N))]
two = rate(lambda: ([w.start() for w in workers], [w.join() for w in workers]))
print(f"physics only: 1 thread {one:,.0f} steps/s, 2 threads {two:,.0f} ({two / one:.2f}x)")

for e in envs:
    e.reset()
go, done = threading.Event(), threading.Event()


def worker() -> None:
    while True:
        go.wait()
        go.clear()
        step(envs[4:])
        done.set()


def vector_steps() -> None:
    for _ in range(N):
        go.set()
        step(envs[:4])
        done.wait()
        done.clear()


threading.Thread(target=worker, daemon=True).start()
seq = rate(lambda: [step(envs) for _ in range(N)])
for interval in (0.005, 0.0005):
    sys.setswitchinterval(interval)
    par = rate(vector_steps)
    print(f"env.step, GIL switch {interval}: 1 thread {seq:,.0f} steps/s, 2 threads {par:,.0f} ({par / seq:.2f}x)")
