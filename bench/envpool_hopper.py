"""EnvPool's Hopper-v5 against Gymnasium's (the reference), and the speed of both backends.

    .venv/bin/python bench/envpool_hopper.py [--episodes 2000] [--speed-steps 4000] [--repeats 3]

Needs ``pip install proxrl[envpool]``. Prints a report (the figures of docs/envpool.md):

1. configuration (frame skip, timestep, dtypes, spaces, time limit, the model both load);
2. a deterministic comparison: EnvPool's reset state (seen whole through
   ``exclude_current_positions_from_observation=False``) is set into Gymnasium's env, both are
   stepped with the same actions, and observations, rewards and terminations are compared step by
   step; the reward of each step is recomputed from Gymnasium's formula with EnvPool's numbers;
3. statistics over many random-action episodes of each (independent seeds);
4. the time limit and the case of a termination on the last allowed step;
5. steps/s of 8 envs with random actions: Gymnasium's SyncVectorEnv, proxrl's EnvPool adapter and
   EnvPool bare.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

ENV = "Hopper-v5"


def pool(n: int, seeds: list[int], **kw):
    import envpool

    return envpool.make(ENV, env_type="gymnasium", num_envs=n, batch_size=n, env_seed=seeds, **kw)


def section(title: str) -> None:
    print(f"\n## {title}")


def configuration() -> None:
    section("configuration")
    import envpool

    g = gym.make(ENV)
    u = g.unwrapped
    p = pool(1, [0])
    c = p.config
    print(f"envpool {envpool.__version__}; gymnasium {gym.__version__}")
    print(
        f"gymnasium: frame_skip={u.frame_skip} timestep={u.model.opt.timestep} dt={u.dt} "
        f"max_steps={g.spec.max_episode_steps}"
    )
    print(f"envpool:   frame_skip={c['frame_skip']} max_steps={c['max_episode_steps']} xml={c['xml_file']}")
    print(f"gymnasium spaces: {g.observation_space} {g.action_space}")
    print(f"envpool spaces:   {p.observation_space} {p.action_space}")
    keys = (
        "ctrl_cost_weight",
        "forward_reward_weight",
        "healthy_reward",
        "healthy_z_min",
        "healthy_angle_min",
        "healthy_angle_max",
        "healthy_state_min",
        "healthy_state_max",
        "reset_noise_scale",
        "terminate_when_unhealthy",
        "legacy_healthy_reward",
        "velocity_min",
        "velocity_max",
    )
    print("envpool config: " + ", ".join(f"{k}={c[k]}" for k in keys))
    print(
        f"gymnasium params: ctrl_cost_weight={u._ctrl_cost_weight} forward_reward_weight={u._forward_reward_weight} "
        f"healthy_reward={u._healthy_reward} healthy_z_range={u._healthy_z_range} "
        f"healthy_angle_range={u._healthy_angle_range} healthy_state_range={u._healthy_state_range} "
        f"reset_noise_scale={u._reset_noise_scale} terminate_when_unhealthy={u._terminate_when_unhealthy}"
    )
    import os

    import mujoco

    gym_xml = u.fullpath
    ep_xml = os.path.join(c["base_path"], "mujoco", "assets_gym", c["xml_file"].replace(".xml", "_envpool.xml"))
    mg, me = mujoco.MjModel.from_xml_path(gym_xml), mujoco.MjModel.from_xml_path(ep_xml)
    fields = (
        "body_pos",
        "body_quat",
        "body_mass",
        "body_inertia",
        "geom_size",
        "geom_pos",
        "geom_quat",
        "geom_friction",
        "jnt_range",
        "dof_damping",
        "dof_armature",
        "actuator_gear",
        "actuator_ctrlrange",
        "qpos0",
        "opt.timestep",
    )
    worst = 0.0
    for f in fields:
        a = getattr(mg.opt, f[4:]) if f.startswith("opt.") else getattr(mg, f)
        b = getattr(me.opt, f[4:]) if f.startswith("opt.") else getattr(me, f)
        worst = max(worst, float(np.max(np.abs(np.asarray(a) - np.asarray(b)))))
    print(
        f"model: EnvPool loads {os.path.basename(ep_xml)}; compiled with MuJoCo {mujoco.__version__}, "
        f"max |difference| over {len(fields)} model fields vs Gymnasium's {os.path.basename(gym_xml)}: {worst:.3g}"
    )
    g.close()
    p.close()


def deterministic(n_traj: int = 50, steps: int = 1000) -> None:
    section(f"deterministic: {n_traj} trajectories, EnvPool state set into Gymnasium, same actions")
    full = pool(
        n_traj, list(range(n_traj)), exclude_current_positions_from_observation=False, terminate_when_unhealthy=False
    )
    default = pool(n_traj, list(range(n_traj)))
    o_full, _ = full.reset()
    o_def, _ = default.reset()
    print(f"default 11-dim reset obs == full 12-dim reset obs[1:]: {np.array_equal(o_def, o_full[:, 1:])}")
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, n_traj, 3))
    envs = [gym.make(ENV, terminate_when_unhealthy=False).unwrapped for _ in range(n_traj)]
    for i, e in enumerate(envs):
        e.reset(seed=i)
        e.set_state(o_full[i, :6].copy(), o_full[i, 6:].copy())
    obs_diff = np.zeros((steps, n_traj))
    rew_diff = np.zeros((steps, n_traj))
    formula_diff = np.zeros((steps, n_traj))
    healthy_disagree = 0
    first_unhealthy_g = np.full(n_traj, -1)
    first_unhealthy_e = np.full(n_traj, -1)
    for t in range(steps):
        og, rg, hg = [], [], []
        for i, e in enumerate(envs):
            o, r, _, _, info = e.step(acts[t, i].astype(np.float32))
            og.append(o)
            rg.append(r)
            hg.append(e.is_healthy)
        oe, re, _, _, ie = full.step(acts[t].astype(np.float32).astype(np.float64))
        og, rg = np.array(og), np.array(rg)
        obs_diff[t] = np.abs(oe[:, 1:] - og).max(axis=1)
        rew_diff[t] = np.abs(re - rg)
        # Gymnasium's formula with EnvPool's numbers: x_velocity + healthy - 1e-3 |a|^2
        z, ang, rest = oe[:, 1], oe[:, 2], oe[:, 3:]
        healthy_e = (z > 0.7) & (ang > -0.2) & (ang < 0.2) & np.all(np.abs(rest) < 100, axis=1)
        a32 = acts[t].astype(np.float32).astype(np.float64)
        formula = ie["x_velocity"] + healthy_e * 1.0 - 1e-3 * np.sum(a32**2, axis=1)
        formula_diff[t] = np.abs(formula - re)
        healthy_disagree += int(np.sum(healthy_e != np.array(hg)))
        for i in range(n_traj):
            if first_unhealthy_g[i] < 0 and not hg[i]:
                first_unhealthy_g[i] = t + 1
            if first_unhealthy_e[i] < 0 and not healthy_e[i]:
                first_unhealthy_e[i] = t + 1
    for t in (0, 9, 99, 999):
        if t < steps:
            print(
                f"step {t + 1:4d}: max |obs diff| {obs_diff[t].max():.3g}  median {np.median(obs_diff[t]):.3g};"
                f"  max |reward diff| {rew_diff[t].max():.3g}"
            )
    print(
        f"max |reward - Gymnasium's formula on EnvPool's state|, all steps: {formula_diff.max():.3g} "
        "(EnvPool's reward is float32)"
    )
    same_first = np.sum(first_unhealthy_g == first_unhealthy_e)
    print(
        f"first unhealthy step equal in {same_first}/{n_traj} trajectories (g {first_unhealthy_g[:10].tolist()}, "
        f"e {first_unhealthy_e[:10].tolist()}); healthy flag disagreements (all steps): {healthy_disagree}"
    )
    # within the first episode (before termination), how large are the differences?
    mask = np.arange(steps)[:, None] < np.where(first_unhealthy_g > 0, first_unhealthy_g, steps)[None, :]
    print(
        f"max |obs diff| up to each trajectory's first unhealthy step: {obs_diff[mask].max():.3g}; "
        f"max |reward diff| there: {rew_diff[mask].max():.3g}"
    )
    full.close()
    default.close()


def _cluster_z(a: list[np.ndarray], b: list[np.ndarray]) -> np.ndarray:
    """z-scores of the difference of the per-step means of two sets of episodes (arrays of shape
    (length, dim)), with standard errors clustered by episode (the steps of one episode are not
    independent)."""

    def mean_se(eps: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        sums = np.array([e.sum(0) for e in eps])
        lens = np.array([len(e) for e in eps])[:, None]
        m = sums.sum(0) / lens.sum()
        se = np.sqrt(np.sum((sums - lens * m) ** 2, axis=0)) / lens.sum()
        return m, se

    (ma, sa), (mb, sb) = mean_se(a), mean_se(b)
    return (ma - mb) / np.sqrt(sa**2 + sb**2)


def _bootstrap_std_z(a: list[np.ndarray], b: list[np.ndarray], n: int = 200) -> np.ndarray:
    """z-scores of the difference of the per-step stds, the standard error from resampling episodes."""
    rng = np.random.default_rng(3)

    def stds(eps: list[np.ndarray]) -> np.ndarray:
        out = []
        for _ in range(n):
            pick = rng.integers(0, len(eps), len(eps))
            out.append(np.concatenate([eps[i] for i in pick]).std(0))
        return np.array(out)

    sa, sb = stds(a), stds(b)
    diff = np.concatenate(a).std(0) - np.concatenate(b).std(0)
    return diff / np.sqrt(sa.var(0) + sb.var(0))


def random_stats(episodes: int) -> None:
    section(f"statistics: {episodes} random-action episodes each (actions uniform in [-1, 1])")
    from proxrl.envpool_backend import EnvPoolVectorEnv

    rng = np.random.default_rng(1)
    runs: dict[str, dict[str, list]] = {}
    # Gymnasium, one env, seeds 10000 + episode
    e = gym.make(ENV)
    r = runs["gymnasium"] = {"obs": [], "rew": [], "term": [], "reset": []}
    for ep in range(episodes):
        o, _ = e.reset(seed=10_000 + ep)
        r["reset"].append(o)
        obs, rew = [], []
        while True:
            o, rw, te, tr, _ = e.step(rng.uniform(-1, 1, 3).astype(np.float32))
            obs.append(o)
            rew.append(rw)
            if te or tr:
                break
        r["obs"].append(np.array(obs))
        r["rew"].append(np.array(rew)[:, None])
        r["term"].append(bool(te))
    e.close()
    # EnvPool through proxrl's adapter (8 envs, same-step autoreset); complete episodes only
    v = EnvPoolVectorEnv(ENV, 8)
    o, _ = v.reset(seed=20_000)
    r = runs["envpool"] = {"obs": [], "rew": [], "term": [], "reset": [*o]}
    cur_obs: list[list] = [[] for _ in range(8)]
    cur_rew: list[list] = [[] for _ in range(8)]
    while len(r["obs"]) < episodes:
        o, rw, te, tr, info = v.step(rng.uniform(-1, 1, (8, 3)).astype(np.float32))
        for i in range(8):
            done = te[i] or tr[i]
            cur_obs[i].append(info["final_obs"][i] if done else o[i])
            cur_rew[i].append(rw[i])
            if done:
                r["obs"].append(np.array(cur_obs[i]))
                r["rew"].append(np.array(cur_rew[i])[:, None])
                r["term"].append(bool(te[i]))
                r["reset"].append(o[i])
                cur_obs[i], cur_rew[i] = [], []
    v.close()
    for name, r in runs.items():
        r["obs"], r["rew"] = r["obs"][:episodes], r["rew"][:episodes]
        lens = np.array([len(x) for x in r["obs"]])
        rets = np.array([x.sum() for x in r["rew"]])
        rew = np.concatenate(r["rew"])[:, 0]
        se = lambda x: x.std(ddof=1) / np.sqrt(len(x))
        print(
            f"{name:9s}: episodes {len(lens)}, length {lens.mean():.2f} ± {se(lens):.2f}, "
            f"return {rets.mean():.2f} ± {se(rets):.2f}, reward/step {rew.mean():.4f}, "
            f"terminated {sum(r['term'][:episodes])}/{len(lens)}, steps {len(rew)}"
        )
    g, p = runs["gymnasium"], runs["envpool"]
    print(f"reward/step difference z (clustered by episode): {_cluster_z(g['rew'], p['rew'])[0]:.2f}")
    og, oe = np.concatenate(g["obs"]), np.concatenate(p["obs"])
    print(f"obs mean per dim   gymnasium {np.round(og.mean(0), 3).tolist()}")
    print(f"obs mean per dim   envpool   {np.round(oe.mean(0), 3).tolist()}")
    print(f"obs std per dim    gymnasium {np.round(og.std(0), 3).tolist()}")
    print(f"obs std per dim    envpool   {np.round(oe.std(0), 3).tolist()}")
    z = _cluster_z(g["obs"], p["obs"])
    print(f"obs mean difference z (clustered by episode): {np.round(z, 2).tolist()} (max |z| {np.abs(z).max():.2f})")
    zs = _bootstrap_std_z(g["obs"], p["obs"])
    print(
        f"obs std difference z (bootstrap over episodes): {np.round(zs, 2).tolist()} (max |z| {np.abs(zs).max():.2f})"
    )
    rg, re_ = np.array(g["reset"]), np.array(p["reset"])
    print(
        f"reset obs: mean |g - e| max {np.abs(rg.mean(0) - re_.mean(0)).max():.2g}; std g {rg.std(0).mean():.5f} "
        f"e {re_.std(0).mean():.5f} (uniform ±0.005 noise gives {0.005 / np.sqrt(3):.5f})"
    )


def _steps_to_end(env) -> tuple[int, np.ndarray, np.ndarray]:
    """Step a 1-env vector env with zero actions until its episode ends: (steps, terminated, truncated)."""
    n = 0
    while True:
        _, _, te, tr, _ = env.step(np.zeros((1, 3)))
        n += 1
        if te[0] or tr[0]:
            return n, te, tr


def time_limit() -> None:
    section("time limit")
    g = gym.make(ENV, terminate_when_unhealthy=False)
    g.reset(seed=0)
    n = 0
    while True:
        _, _, te, tr, _ = g.step(np.zeros(3, np.float32))
        n += 1
        if te or tr:
            break
    print(f"gymnasium, terminate_when_unhealthy=False: episode ends at step {n}, terminated={te} truncated={tr}")
    p = pool(1, [0], terminate_when_unhealthy=False)
    p.reset()
    n, te, tr = _steps_to_end(p)
    print(
        f"envpool bare, terminate_when_unhealthy=False: episode ends at step {n}, terminated={te[0]} truncated={tr[0]}"
    )
    from proxrl.envpool_backend import EnvPoolVectorEnv

    v = EnvPoolVectorEnv(ENV, 1, terminate_when_unhealthy=False)
    v.reset(seed=0)
    n, te, tr = _steps_to_end(v)
    print(
        f"proxrl adapter, terminate_when_unhealthy=False: episode ends at step {n}, "
        f"terminated={te[0]} truncated={tr[0]}"
    )
    # a termination on the last allowed step: limit k, find episodes whose termination falls on step k
    k, n_envs = 15, 256
    seeds = list(range(n_envs))
    capped, free = pool(n_envs, seeds, max_episode_steps=k), pool(n_envs, seeds, max_episode_steps=10**9)
    capped.reset()
    free.reset()
    rng = np.random.default_rng(2)
    flags = []
    for _t in range(k):
        a = rng.uniform(-1, 1, (n_envs, 3))
        _, _, tc, rc, _ = capped.step(a)
        _, _, tf, rf, infof = free.step(a)
    hit = np.flatnonzero(tf & (infof["elapsed_step"] == k))
    flags = {(bool(tc[i]), bool(rc[i])) for i in hit}
    print(
        f"envpool bare, limit {k}: {len(hit)} of {n_envs} envs terminate on step {k}; "
        f"reported (terminated, truncated) there: {sorted(flags)}"
    )
    v = EnvPoolVectorEnv(ENV, n_envs, max_episode_steps=k)
    v.reset(seed=0)
    rng = np.random.default_rng(2)
    for _t in range(k):
        _, _, ta, ra, _ = v.step(rng.uniform(-1, 1, (n_envs, 3)))
    flags = {(bool(ta[i]), bool(ra[i])) for i in hit}
    print(f"proxrl adapter, limit {k}, same seeds and actions: reported there: {sorted(flags)}")
    v.close()
    gh = []
    for s in range(200):
        e = gym.make(ENV, max_episode_steps=k)
        e.reset(seed=s)
        r2 = np.random.default_rng(s)
        n = 0
        for _t in range(k):
            _, _, te, tr, _ = e.step(r2.uniform(-1, 1, 3).astype(np.float32))
            n += 1
            if te or tr:
                break
        if n == k and te:
            gh.append((bool(te), bool(tr)))
    print(f"gymnasium, limit {k}: {len(gh)} of 200 episodes terminate on step {k}; reported there: {sorted(set(gh))}")
    capped.close()
    free.close()


def speed(steps: int, repeats: int, n: int = 8) -> None:
    section(f"speed: {n} envs, random actions, {steps} vector steps x {repeats} repeats")
    import os

    from proxrl.envpool_backend import EnvPoolVectorEnv
    from proxrl.envs import make_vec_env

    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, n, 3)).astype(np.float32)
    makers = {
        "gymnasium SyncVectorEnv (SAME_STEP)": lambda: make_vec_env(ENV, n),
        "envpool via proxrl adapter": lambda: EnvPoolVectorEnv(ENV, n),
        "envpool via proxrl adapter, num_threads=1": lambda: EnvPoolVectorEnv(ENV, n, num_threads=1),
    }
    results: dict[str, list[float]] = {k: [] for k in [*makers, "envpool bare (NEXT_STEP)"]}
    for _rep in range(repeats):
        for name, make in makers.items():
            v = make()
            v.reset(seed=0)
            t0 = time.perf_counter()
            for t in range(steps):
                v.step(acts[t])
            results[name].append(steps * n / (time.perf_counter() - t0))
            v.close()
        p = pool(n, list(range(n)))
        p.reset()
        a64 = acts.astype(np.float64)
        t0 = time.perf_counter()
        for t in range(steps):
            p.step(a64[t])
        results["envpool bare (NEXT_STEP)"].append(steps * n / (time.perf_counter() - t0))
        p.close()
    print(f"loadavg {os.getloadavg()}, cpus {os.cpu_count()}")
    for name, r in results.items():
        print(f"{name:45s}: {np.mean(r):8.0f} steps/s  (runs: {', '.join(f'{x:.0f}' for x in r)})")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=2000)
    p.add_argument("--speed-steps", type=int, default=4000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--only", choices=["config", "det", "stats", "limit", "speed"], default=None)
    args = p.parse_args()
    parts = {
        "config": configuration,
        "det": deterministic,
        "stats": lambda: random_stats(args.episodes),
        "limit": time_limit,
        "speed": lambda: speed(args.speed_steps, args.repeats),
    }
    for name, fn in parts.items():
        if args.only in (None, name):
            fn()


if __name__ == "__main__":
    main()
