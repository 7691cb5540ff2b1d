"""The HalfCheetah/Hopper study of results/halfcheetah_seeds and results/hopper, repeated in Stable-Baselines3:
SB3's ``PPO`` against ``proxrl.sb3.PCPPO`` (entropy, squared distance, EMA anchor with decay 0.99, k = 0.01).

    nice -n 19 .venv-torch/bin/python experiments/sb3_replication.py run --out runs/sb3_replication
    .venv-torch/bin/python experiments/sb3_replication.py report --out runs/sb3_replication --results results/sb3

``run`` trains the missing runs ``--workers`` at a time (default 1; one core each), each in its own
process (``nice -n 19``, torch at one thread), started in the order seed 0 of (HalfCheetah ppo,
HalfCheetah pc-ppo, Hopper ppo, Hopper pc-ppo), then seed 1, ..., so that whatever has finished is
paired by seed. ``--from-results results/sb3`` first adopts the committed runs as finished (their CSV
copied into ``--out`` with a ``.done`` marker), which is how a fresh machine continues the study.
It is resumable: finished runs (a
``.done`` marker) are skipped; an unfinished run continues from its last checkpoint (every
``--checkpoint-every`` steps: the model with its anchor and k, VecNormalize's statistics, the CSV so
far). A continued run resets its environments, so it is not bit-identical to an uninterrupted one.

Each run writes ``<out>/<env>/<algo>_seed<s>.csv`` with one row per rollout: ``global_step``,
``episodic_return`` (mean undiscounted return of the episodes that ended in that rollout, from SB3's
Monitor, before VecNormalize), ``episodic_length``, ``episodes``, ``entropy`` (the policy's Gaussian
entropy after the rollout's update; state-independent std), ``log_std``, the proximity metrics, ``sps``.

The protocol is proxrl's defaults (the paper's PPO): 8 envs x 256 steps, 10 epochs of 32 minibatches
of 64, Adam 3e-4 annealed linearly to 0 (eps 1e-5), gamma 0.99, GAE 0.95, clip 0.2, value clipping
0.2, c_v 0.5, no entropy bonus, gradient norm 0.5, advantage normalisation, separate 64-64 tanh actor
and critic, log-std 0, observation and reward normalisation clipped at 10; 1M steps.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ENVS = ("HalfCheetah-v5", "Hopper-v5")
ALGOS = ("ppo", "pc-ppo")
HYPER = dict(
    n_steps=256,
    batch_size=64,
    n_epochs=10,
    gamma=0.99,
    gae_lambda=0.95,
    clip_range=0.2,
    clip_range_vf=0.2,
    ent_coef=0.0,
    vf_coef=0.5,
    max_grad_norm=0.5,
    normalize_advantage=True,
)
N_ENVS = 8
PROXIMITY = {"statistic": "entropy", "distance": "squared", "anchor": "ema", "decay": 0.99, "k": 0.01}
COLUMNS = ["global_step", "iteration", "episodic_return", "episodic_length", "episodes", "entropy", "log_std"]
COLUMNS += [f"proximity/entropy/{k}" for k in ("statistic", "anchor", "distance", "penalty", "k")]
COLUMNS += ["sps", "time"]


def run_paths(out: Path, env_id: str, algo: str, seed: int) -> dict[str, Path]:
    d = out / env_id
    stem = f"{algo}_seed{seed}"
    return {
        "csv": d / f"{stem}.csv",
        "done": d / f"{stem}.done",
        "ckpt": d / "checkpoints" / stem,
    }


def train_one(out: Path, env_id: str, algo: str, seed: int, total_steps: int, checkpoint_every: int) -> None:
    """One run in this process (resumes from its checkpoint if there is one)."""
    import numpy as np
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from proxrl.sb3 import PCPPO

    torch.set_num_threads(1)
    paths = run_paths(out, env_id, algo, seed)
    paths["csv"].parent.mkdir(parents=True, exist_ok=True)
    ckpt = paths["ckpt"]
    cls = PCPPO if algo == "pc-ppo" else PPO
    venv = make_vec_env(env_id, n_envs=N_ENVS, seed=seed)
    batch = N_ENVS * HYPER["n_steps"]
    # proxrl's (and CleanRL's) annealing: update i of N at lr * (1 - (i - 1) / N). SB3 evaluates the schedule
    # after the rollout, at progress 1 - i / N, so shift it by one update.
    anneal = lambda progress: 3e-4 * min(1.0, progress + batch / total_steps)
    resumed = (ckpt / "model.zip").exists() and (ckpt / "vecnormalize.pkl").exists()
    if resumed:
        env = VecNormalize.load(str(ckpt / "vecnormalize.pkl"), venv)
        model = cls.load(ckpt / "model.zip", env=env, device="cpu")
        with open(paths["csv"]) as fh:  # keep the rows up to the checkpoint
            rows = [r for r in csv.DictReader(fh) if int(r["global_step"]) <= model.num_timesteps]
        start = model.num_timesteps
    else:
        env = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=10.0, clip_reward=10.0, gamma=0.99)
        kw = dict(HYPER, learning_rate=anneal, seed=seed, device="cpu", verbose=0)
        kw["policy_kwargs"] = dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.Tanh)
        if algo == "pc-ppo":
            kw["proximity"] = dict(PROXIMITY)
        model = cls("MlpPolicy", env, **kw)
        rows, start = [], 0

    t0 = time.time()
    fh = open(paths["csv"], "w", newline="")  # noqa: SIM115
    writer = csv.DictWriter(fh, fieldnames=COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    fh.flush()

    class Recorder(BaseCallback):
        """One CSV row per rollout; a checkpoint every ``checkpoint_every`` steps."""

        def __init__(self) -> None:
            super().__init__()
            self.returns: list[float] = []
            self.lengths: list[float] = []
            self.iteration = len(rows)
            self.last_ckpt = start
            self.t_last, self.steps_last = time.time(), start

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    self.returns.append(float(info["episode"]["r"]))
                    self.lengths.append(float(info["episode"]["l"]))
            return True

        def _on_rollout_start(self) -> None:
            if self.iteration == len(rows) and self.num_timesteps == start:
                return  # the first rollout: nothing trained yet
            self._write()

        def _write(self) -> None:
            m = self.model
            self.iteration += 1
            now = time.time()
            log_std = m.policy.log_std.detach()
            ent = float(torch.sum(log_std + 0.5 * (np.log(2 * np.pi) + 1.0)))
            vals = m.logger.name_to_value
            row = {
                "global_step": m.num_timesteps,
                "iteration": self.iteration,
                "episodic_return": np.mean(self.returns) if self.returns else "",
                "episodic_length": np.mean(self.lengths) if self.lengths else "",
                "episodes": len(self.returns),
                "entropy": ent,
                "log_std": float(log_std.mean()),
                "sps": (m.num_timesteps - self.steps_last) / max(now - self.t_last, 1e-9),
                "time": now - t0,
            }
            for k in COLUMNS:
                if k.startswith("proximity/"):
                    row[k] = vals.get(k, "")
            writer.writerow(row)
            fh.flush()
            self.returns, self.lengths = [], []
            self.t_last, self.steps_last = now, m.num_timesteps
            if checkpoint_every and m.num_timesteps - self.last_ckpt >= checkpoint_every:
                ckpt.mkdir(parents=True, exist_ok=True)
                m.save(ckpt / "model_tmp.zip")
                os.replace(ckpt / "model_tmp.zip", ckpt / "model.zip")
                m.get_vec_normalize_env().save(str(ckpt / "vecnormalize.pkl"))
                self.last_ckpt = m.num_timesteps

        def _on_training_end(self) -> None:
            self._write()

    rec = Recorder()
    model.learn(total_steps - start, callback=rec, reset_num_timesteps=not resumed)
    fh.close()
    paths["done"].write_text(
        json.dumps({"steps": model.num_timesteps, "resumed": resumed, "seconds": time.time() - t0})
    )


def plan(seeds: list[int], envs: list[str], algos: list[str]) -> list[tuple[str, str, int]]:
    return [(e, a, s) for s in seeds for e in envs for a in algos]


def adopt_finished(out: Path, results: Path, runs: list[tuple[str, str, int]]) -> list[tuple[str, str, int]]:
    """Copy the committed CSV of each run in ``runs`` that ``results`` holds and ``out`` has not finished
    into ``out``, with its ``.done`` marker (so a fresh machine's run dir skips what is committed);
    returns the runs adopted."""
    adopted = []
    for env_id, algo, seed in runs:
        paths = run_paths(out, env_id, algo, seed)
        committed = run_paths(results, env_id, algo, seed)["csv"]
        if paths["done"].exists() or not committed.exists():
            continue
        paths["csv"].parent.mkdir(parents=True, exist_ok=True)
        paths["csv"].write_bytes(committed.read_bytes())
        paths["done"].write_text(json.dumps({"adopted_from": str(committed)}))
        adopted.append((env_id, algo, seed))
    return adopted


def run_command(args: argparse.Namespace, env_id: str, algo: str, seed: int) -> list[str]:
    """The ``one`` command of a run (``nice -n 19``, its own process)."""
    cmd = ["nice", "-n", "19", sys.executable, __file__, "one", "--out", str(args.out), "--env", env_id]
    cmd += ["--algo", algo, "--seed", str(seed), "--total-steps", str(args.total_steps)]
    return cmd + ["--checkpoint-every", str(args.checkpoint_every)]


def cmd_run(args: argparse.Namespace) -> None:
    if args.workers < 1:
        raise SystemExit(f"--workers {args.workers} is invalid: it must be at least 1 (runs at once)")
    out = Path(args.out)
    runs = plan(args.seeds, args.envs, args.algos)
    if args.from_results:
        for run in adopt_finished(out, Path(args.from_results), runs):
            print("adopted", *run, "from", args.from_results, flush=True)
    todo = [r for r in runs if not run_paths(out, *r)["done"].exists()]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    running: list[tuple[subprocess.Popen, tuple[str, str, int]]] = []
    failed = []
    while todo or running:
        while todo and len(running) < args.workers:  # in plan order, so finished runs stay paired by seed
            run = todo.pop(0)
            print(time.strftime("%H:%M:%S"), "start", *run, flush=True)
            running.append((subprocess.Popen(run_command(args, *run), env=env), run))
        time.sleep(1.0)
        for proc, run in [pr for pr in running if pr[0].poll() is not None]:
            running.remove((proc, run))
            print(time.strftime("%H:%M:%S"), "done" if proc.returncode == 0 else f"FAILED ({proc.returncode})", *run)
            if proc.returncode != 0:
                failed.append(run)
    if failed:
        raise SystemExit(f"{len(failed)} run(s) failed: {failed}")


def cmd_one(args: argparse.Namespace) -> None:
    train_one(Path(args.out), args.env, args.algo, args.seed, args.total_steps, args.checkpoint_every)


PROXRL = {  # the JAX study this replicates (results/halfcheetah_seeds, results/hopper; 10 seeds each)
    "HalfCheetah-v5": "proxrl: PPO 1738, PC-PPO 2584, paired difference +846 (the one rule's 95% CI [285, 1407], "
    "permutation p = 0.014: holds); 6/10 PC-PPO seeds left PPO's plateau (1,684-1,826), 0/10 PPO seeds",
    "Hopper-v5": "proxrl: PPO 2593, PC-PPO 2657, paired difference +63 [-353, 479]: inconclusive (no difference "
    "shown, no equivalence within 10% of PPO's return either); final entropy 0.19 vs 0.50",
}
CLAIMS = {
    "HalfCheetah-v5": "does the HalfCheetah effect (+846 [285, 1407] in proxrl, holds) replicate in SB3?",
    "Hopper-v5": "does the Hopper null result replicate in SB3?",
}
MIN_SEEDS = 10


def _env_section(env_id: str, groups: dict, algos: list[str], res: Path) -> tuple[list[str], str]:
    """The tables and lines of one environment, and its one-sentence verdict (or why there is none)."""
    import numpy as np

    from proxrl.analysis import (
        binned_curve,
        bootstrap_ci,
        bootstrap_diff_ci,
        final_entropy,
        final_return,
        format_verdict,
        iqm,
    )
    from proxrl.analysis import verdict as rule
    from proxrl.plotting import plot_metric

    lines = [f"### {env_id}", "", PROXRL[env_id] + ".", ""]
    done_groups = {a: list(g.values()) for a, g in groups.items() if g}
    if done_groups:
        plot_metric(done_groups, "episodic_return", res / env_id / "reward.png", "episodic return", env_id)
        plot_metric(done_groups, "entropy", res / env_id / "entropy.png", "policy entropy", f"{env_id}: entropy")
    lines += ["| method | finished runs | final return | IQM | 95% CI | final entropy |", "|---|---|---|---|---|---|"]
    finals: dict[str, dict[int, float]] = {}
    ents: dict[str, dict[int, float]] = {}
    for algo in algos:
        runs = groups[algo]
        if not runs:
            lines.append(f"| {algo} | 0 | - | - | - | - |")
            continue
        finals[algo] = {s: final_return(m["global_step"], m["episodic_return"]) for s, m in runs.items()}
        ents[algo] = {s: final_entropy(m["entropy"]) for s, m in runs.items()}
        x = np.array(list(finals[algo].values()))
        ci = "[{:.0f}, {:.0f}]".format(*bootstrap_ci(x)) if len(x) > 1 else "n/a (1 run)"
        lines.append(
            f"| {algo} | {len(x)} | {x.mean():.0f} | {iqm(x):.0f} | {ci} | {np.mean(list(ents[algo].values())):.2f} |"
        )
    lines.append("")
    for algo in algos:
        if algo in finals:
            lines.append(
                f"- {algo}, final return by seed: "
                + ", ".join(f"{s}: {v:.0f}" for s, v in sorted(finals[algo].items()))
                + "; final entropy: "
                + ", ".join(f"{s}: {v:.2f}" for s, v in sorted(ents[algo].items()))
            )
            edges = np.linspace(0, 1_000_000, 11)
            curves = [binned_curve(m["global_step"], m["entropy"], edges) for m in groups[algo].values()]
            lines.append(
                f"- {algo}, mean entropy per 100k steps: " + ", ".join(f"{v:.2f}" for v in np.mean(curves, axis=0))
            )
    base, pc = algos[0], algos[-1]
    if base in finals and pc in finals:
        fb, fp = np.array(list(finals[base].values())), np.array(list(finals[pc].values()))
        if len(fb) > 1 and len(fp) > 1:
            lo, hi = bootstrap_diff_ci(fp, fb)
            lines.append(f"- {pc} minus {base}, unpaired: {fp.mean() - fb.mean():+.0f} (95% CI [{lo:.0f}, {hi:.0f}])")
        paired = sorted(set(finals[base]) & set(finals[pc]))
        if paired:
            d = np.array([finals[pc][s] - finals[base][s] for s in paired])
            ci = "95% CI [{:.0f}, {:.0f}]".format(*bootstrap_ci(d)) if len(d) > 1 else "no CI from 1 pair"
            lines.append(f"- {pc} minus {base}, paired by seed ({len(paired)} seeds): {d.mean():+.0f} ({ci})")
        lo_b, hi_b = fb.min(), fb.max()
        above = sorted(s for s, v in finals[pc].items() if v > hi_b)
        lines.append(
            f"- {base}'s final returns span {lo_b:.0f}-{hi_b:.0f}; {pc} seeds above {base}'s best: "
            f"{len(above)}/{len(fp)} ({', '.join(map(str, above)) or 'none'}) (descriptive)"
        )
    lines.append("")
    n = min((len(groups[a]) for a in algos), default=0)
    if n < MIN_SEEDS:
        counts = ", ".join(f"{a}: {len(groups[a])}" for a in algos)
        verdict = (
            f"{CLAIMS[env_id]} **No verdict**: of the {MIN_SEEDS} seeds per method, {counts} have finished, and "
            "no conclusion is drawn from incomplete runs."
        )
    else:
        # the project's one rule (docs/statistics.md), paired by seed
        paired = sorted(set(finals[base]) & set(finals[pc]))
        a_, b_ = (np.array([finals[k][s] for s in paired]) for k in (pc, base))
        if env_id == "HalfCheetah-v5":
            v = rule(a_, b_, paired=True, direction=1)
            ok = v["verdict"] == "holds"
            verdict_line = (
                f"{CLAIMS[env_id]} {'Yes' if ok else 'No'}: in SB3, PC-PPO minus PPO is "
                f"{format_verdict(v)} under the one rule (docs/statistics.md)."
            )
        else:
            margin = 0.1 * float(np.mean(b_))  # the rule's equivalence margin: 10% of PPO's mean return
            v = rule(a_, b_, paired=True, direction=1, margin=margin)
            if v["verdict"] == "equivalent":
                answer = "Yes, and more: PC-PPO is shown equivalent to PPO within 10% of PPO's return"
            elif v["verdict"] == "inconclusive":
                answer = "Yes: no difference is shown, as in proxrl (and no equivalence either)"
            else:
                answer = f"No: PC-PPO's return {'exceeds' if v['verdict'] == 'holds' else 'falls below'} PPO's"
            verdict_line = f"{CLAIMS[env_id]} {answer}; {format_verdict(v)} (docs/statistics.md)."
        verdict = verdict_line
    return lines, verdict


def cmd_report(args: argparse.Namespace) -> None:
    """Copy the finished runs' CSVs to --results and write its REPORT.md (status, tables, one verdict per claim)."""
    import shutil

    from proxrl.analysis import read_metrics

    out, res = Path(args.out), Path(args.results)
    res.mkdir(parents=True, exist_ok=True)
    status = [
        "| env | method | finished runs | seeds finished | unfinished (last step in its CSV) |",
        "|---|---|---|---|---|",
    ]
    body, verdicts = [], []
    for env_id in args.envs:
        groups: dict[str, dict[int, dict]] = {a: {} for a in args.algos}
        partial: dict[str, dict[int, int]] = {a: {} for a in args.algos}
        for algo in args.algos:
            for s in args.seeds:
                p = run_paths(out, env_id, algo, s)
                if p["done"].exists():
                    dst = res / env_id / f"{algo}_seed{s}.csv"
                    dst.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy(p["csv"], dst)
                    groups[algo][s] = read_metrics(dst)
                elif p["csv"].exists():
                    m = read_metrics(p["csv"])
                    partial[algo][s] = int(m["global_step"][-1]) if m else 0
            done = sorted(groups[algo])
            status.append(
                f"| {env_id} | {algo} | {len(done)} of {len(args.seeds)} | {', '.join(map(str, done)) or '-'} | "
                + (", ".join(f"seed {s}: {v:,}" for s, v in partial[algo].items()) or "-")
                + " |"
            )
        lines, verdict = _env_section(env_id, groups, args.algos, res)
        body += lines
        verdicts.append(f"- {verdict}")
    cmd = "nice -n 19 .venv-torch/bin/python experiments/sb3_replication.py run --out " + args.out
    report = [
        "# SB3 replication: PPO vs PC-PPO (proxrl.sb3.PCPPO) on HalfCheetah-v5 and Hopper-v5",
        "",
        "Runs: `" + cmd + "` (resumable; run it again to continue).",
        f"Report: `.venv-torch/bin/python experiments/sb3_replication.py report --out {args.out} "
        f"--results {args.results}`",
        f"Machine: {os.cpu_count()} cores, {platform.platform()}; one training process at a time, torch at 1 thread.",
        "Protocol: proxrl's defaults (results/hopper, results/halfcheetah_seeds), see the docstring of "
        "experiments/sb3_replication.py; PC-PPO = entropy, squared distance, EMA anchor (decay 0.99), k = 0.01. "
        "Final return: mean episodic return over the last 100k steps; CIs: 95% percentile bootstrap over seeds; "
        "final entropy: mean over the last 20 rollouts.",
        "",
        "## Verdicts",
        "",
        *verdicts,
        "",
        "## Which runs are done",
        "",
        *status,
        "",
        "## Results of the finished runs",
        "",
        *body,
    ]
    (res / "REPORT.md").write_text("\n".join(report) + "\n")
    print("\n".join(report))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("run", "one", "report"):
        p = sub.add_parser(name)
        p.add_argument("--out", default="runs/sb3_replication")
        p.add_argument("--total-steps", type=int, default=1_000_000)
        p.add_argument("--checkpoint-every", type=int, default=100_000)
        p.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
        p.add_argument("--envs", nargs="+", default=list(ENVS))
        p.add_argument("--algos", nargs="+", default=list(ALGOS))
        if name == "run":
            p.add_argument("--workers", type=int, default=1, help="runs at once (one core each: torch at 1 thread)")
            p.add_argument(
                "--from-results", default=None, help="adopt the runs this folder holds (e.g. results/sb3) as finished"
            )
        if name == "one":
            p.add_argument("--env", required=True)
            p.add_argument("--algo", required=True, choices=ALGOS)
            p.add_argument("--seed", type=int, required=True)
        if name == "report":
            p.add_argument("--results", default="results/sb3")
    args = ap.parse_args()
    {"run": cmd_run, "one": cmd_one, "report": cmd_report}[args.cmd](args)


if __name__ == "__main__":
    main()
