"""Power analysis of the primary family (issue 35, experiments/PRIMARY.md), from the committed per-seed CSVs.

    .venv/bin/python experiments/power.py                 # writes results/primary/POWER.md and power.csv
    .venv/bin/python experiments/power.py --sims 300      # quicker, noisier (the committed file used the default)
    .venv/bin/python experiments/power.py --equivalence-only  # rewrite sections 1 and 3 only (no simulation)

For each task and each primary measure (final return, final entropy, largest drawdown of the smoothed return;
experiments/primary.py) it reads every committed 1M-step PC-PPO/PPO pairing of that task, takes the per-seed
differences and their standard deviation (SD), and sizes the study for the sizing SD (the largest SD over the
task's pairings: the conservative choice). Then:

* ``n (t)``: seeds for 80% power of the paired t-test at the Bonferroni level 0.05 / 6 (the strictest step of
  Holm over the six primary claims; Holm can only reject more), from the noncentral t distribution.
* ``n (rule)``: the same for the rule itself (docs/statistics.md: the envelope of the 95% t- and BCa intervals
  excludes 0 on the claimed side AND the exact sign-flip p, Holm-adjusted, < 0.05), by simulation: normal
  per-seed differences with the sizing SD, ``--sims`` studies per n; the sign-flip test is exact up to 16 pairs
  and uses 10,000 random sign vectors above (the rule uses 100,000; a look whose threshold is below the
  rule's smallest p, 1 / 100,001, cannot pass), BCa 2,000 resamples (the rule 10,000).
* power at the planned seeds (PRIMARY.md) for the smallest effect of interest, with and without the
  two-look O'Brien-Fleming design, and the expected number of seeds under it;
* the equivalence margin reachable with 80% power when the true difference is 0, at the level TOST is read at
  (PRIMARY.md's amendment of 2026-12-22: once per claim, at the look at which its task's runs stop, at
  0.1 x 0.05 / 6 at looks 1 and 2 and 0.8 x 0.05 / 6 at look 3, on the seeds of that look), with the unamended
  0.05 / 6 at all the seeds beside it, and the seeds ±10% of the tuned PPO's return would need at look 3's level.

``--equivalence-only`` rewrites the header and section 3 (no simulation) and keeps sections 1 and 2 and
power_claims.csv as the last full run wrote them (a full run takes about 15 minutes on the 2-core machine).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parent))
from primary import ALPHA_EQ_FINAL, ALPHA_EQ_INTERIM, CLAIMS, ENVS, FAMILY, TASKS, measures  # noqa: E402

from proxrl.analysis import bca_ci, sign_flip_test  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RES = ROOT / "results"
OUT = RES / "primary"
ALPHA = 0.05
M = len(FAMILY)  # 6
ALPHA_B = ALPHA / M
LOOKS = 3  # the group-sequential design: looks after 1/3, 2/3 and all of the planned seeds
POWER = 0.8
# The planned seeds per task and its interim look (PRIMARY.md): fixed here, before any final run.
PLANNED = {"hopper": 198, "halfcheetah": 162}
# The tuned PPO's mean final return on fresh seeds 20-29 (results/tuned_<task>/REPORT.md): the base of the
# smallest effect of interest (10% of it) until the equal-terms tuning selects a new PPO.
TUNED_PPO = {"hopper": ("tuned_hopper", "ppo"), "halfcheetah": ("tuned_halfcheetah", "ppo")}
ENTROPY_SESOI = 0.5  # nats (docs/statistics.md's entropy margin)

# Every committed 1M-step paired PC-PPO / PPO comparison per task: (label, folder, PC-PPO name, PPO name, seeds).
PAIRS = {
    "hopper": [
        ("defaults, seeds 0-9", "hopper", "pc-ppo", "ppo", range(10)),
        ("lr 1e-3 / log-std -1, seeds 0-9", "hopper_cell_seeds", "pc-ppo", "ppo", range(10)),
        ("lr 1e-3 / log-std -1, seeds 10-19", "confirm_hopper_cell", "pc-ppo", "ppo", range(10, 20)),
        ("tuned (issue 18), seeds 20-29", "tuned_hopper", "pc-ppo", "ppo", range(20, 30)),
    ],
    "halfcheetah": [
        ("defaults, seeds 0-9", "halfcheetah_seeds", "pc-ppo", "ppo", range(10)),
        ("defaults, seeds 10-19", "confirm_halfcheetah_1m", "pc-ppo", "ppo", range(10, 20)),
        ("tuned (issue 18), seeds 20-29", "tuned_halfcheetah", "pc-ppo", "ppo", range(20, 30)),
        ("PC-PPO k 0.01 at PPO's tuned cell, 20-29", "tuned_halfcheetah/explore_logstd", "0.01", "ppo", range(20, 30)),
    ],
}


def pair_diffs(folder: str, a: str, b: str, seeds) -> dict[str, np.ndarray]:
    """Per-seed PC-PPO minus PPO of each measure."""
    out: dict[str, list[float]] = {}
    for s in seeds:
        ma, mb = measures(RES / folder / f"{a}_seed{s}.csv"), measures(RES / folder / f"{b}_seed{s}.csv")
        for k in ma:
            out.setdefault(k, []).append(ma[k] - mb[k])
    return {k: np.array(v) for k, v in out.items()}


def n_t(d: float, alpha: float = ALPHA_B, power: float = POWER) -> int:
    """Smallest n with power >= ``power`` for the two-sided paired t-test at ``alpha``, standardised effect d."""
    for n in range(3, 5000):
        crit = stats.t.ppf(1 - alpha / 2, n - 1)
        if stats.nct.sf(crit, n - 1, d * np.sqrt(n)) >= power:
            return n
    return 5000


_SIGNS: dict[int, np.ndarray] = {}
RULE_FLIPS = 100_000  # the rule's random sign vectors above 16 pairs: its p is never below 1 / (1 + RULE_FLIPS)


def _signflip_p(d: np.ndarray, flips: int = 10_000) -> float:
    """The sign-flip p: exact up to 16 pairs (the rule's own function); above, ``flips`` random sign vectors,
    one fixed set per n (a Monte Carlo reference set shared by the simulated studies)."""
    n = len(d)
    if n <= 16:
        return sign_flip_test(d)
    if n not in _SIGNS:
        _SIGNS[n] = 2.0 * np.random.default_rng(n).integers(0, 2, size=(flips, n)) - 1.0
    obs = abs(d.mean())
    hits = (np.abs(_SIGNS[n] @ d / n) >= obs - 1e-12 * max(1.0, obs)).sum()
    return float((1 + hits) / (1 + flips))


def rule_passes(d: np.ndarray, direction: int, p_level: float, rng: np.random.Generator) -> bool:
    """The rule's "holds" for one simulated study: the 95% envelope excludes 0 on the claimed side and the
    sign-flip p < ``p_level`` (the Holm step's level)."""
    n = len(d)
    m, se = d.mean(), d.std(ddof=1) / np.sqrt(n)
    h = stats.t.ppf(0.975, n - 1) * se
    lo, hi = m - h, m + h
    if (direction > 0 and lo <= 0) or (direction < 0 and hi >= 0):
        return False  # the t-interval alone already fails; the envelope can only be wider
    if p_level <= 1.0 / (1 + RULE_FLIPS) and n > 16:
        return False  # the rule's sign-flip p cannot go this low above 16 pairs
    blo, bhi = bca_ci(d, n_boot=2000, seed=int(rng.integers(1 << 31)))
    lo, hi = min(lo, blo), max(hi, bhi)
    if (direction > 0 and lo <= 0) or (direction < 0 and hi >= 0):
        return False
    return _signflip_p(d) < p_level


def rule_power(sd: float, delta: float, n: int, direction: int, sims: int, seed: int, p_level: float = ALPHA_B):
    rng = np.random.default_rng(seed)
    hits = sum(rule_passes(rng.normal(direction * delta, sd, n), direction, p_level, rng) for _ in range(sims))
    return hits / sims


def obf_bounds(alpha: float, looks: int = LOOKS) -> list[float]:
    """Two-sided nominal p thresholds of a ``looks``-look group-sequential design at equal information fractions
    k / looks, with the Lan-DeMets O'Brien-Fleming spending function alpha(t) = 2 - 2 Phi(z_{1-alpha/2} / sqrt(t)):
    look k's critical |z| is set so that P(cross by look k) under H0 = alpha(t_k) (Brownian-motion correlations
    sqrt(t_i / t_j)). Deterministic: the normal integrals use a fixed seed."""
    from itertools import product

    z = stats.norm.ppf(1 - alpha / 2)
    ts = [(k + 1) / looks for k in range(looks)]
    crit: list[float] = []
    for k, t in enumerate(ts):
        spent = 2 - 2 * stats.norm.cdf(z / np.sqrt(t))
        cov = np.array([[np.sqrt(min(a, b) / max(a, b)) for b in ts[: k + 1]] for a in ts[: k + 1]])
        # Genz's integration is randomised: a fixed seed makes the thresholds the same in every run (PRIMARY.md,
        # amendment of 2026-12-22 09:40 UTC); its error at scipy's default abseps 1e-5 moves look 3's threshold by
        # 7e-6 from the converged value (0.0078768 against 0.0078702 at 1e-9)
        mvn = stats.multivariate_normal(np.zeros(k + 1), cov, seed=0)

        def cross(c: float, mvn=mvn, k=k) -> float:  # P(|Z_i| > c_i for some i <= k) under H0
            cs = [*crit, c]
            inside = 0.0
            for signs in product((1, -1), repeat=k + 1):
                corner = [s * ci for s, ci in zip(signs, cs, strict=True)]
                inside += np.prod([1 if s > 0 else -1 for s in signs]) * mvn.cdf(corner)
            return 1 - inside

        lo, hi = 0.5, 8.0
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if cross(mid) > spent else (lo, mid)
        crit.append(hi)
    return [float(2 - 2 * stats.norm.cdf(c)) for c in crit]


def gsd_power(sd, delta, n, direction, sims, seed, bounds):
    """The group-sequential design at ``n`` seeds: looks after n k / len(bounds) seeds; at a look the claim stops
    for efficacy if the rule passes at that look's threshold, and (non-binding, a choice that cannot raise the
    type I error) for futility at an interim look if the mean difference is not on the claimed side. Returns
    (power, share stopped for efficacy at the first look, expected seeds)."""
    rng = np.random.default_rng(seed)
    looks = [n * (k + 1) // len(bounds) for k in range(len(bounds))]
    hit = first = used = 0
    for _ in range(sims):
        d = rng.normal(direction * delta, sd, n)
        for k, (nk, pk) in enumerate(zip(looks, bounds, strict=True)):
            if rule_passes(d[:nk], direction, pk, rng):
                hit += 1
                first += k == 0
                used += nk
                break
            if k < len(looks) - 1 and direction * d[:nk].mean() <= 0:
                used += nk
                break
        else:
            used += n
    return hit / sims, first / sims, used / sims


def tost_margin(sd: float, n: int, alpha: float = ALPHA_B, power: float = POWER) -> float:
    """The margin TOST at ``alpha`` reaches with probability ``power`` when the true difference is 0 (t approx.)."""
    return float((stats.t.ppf(1 - alpha, n - 1) + stats.t.ppf(1 - (1 - power) / 2, n - 1)) * sd / np.sqrt(n))


def tost_n(sd: float, margin: float, alpha: float = ALPHA_B, power: float = POWER) -> int:
    for n in range(3, 20000):
        if tost_margin(sd, n, alpha, power) <= margin:
            return n
    return 20000


def section2(sizing: dict, base: dict, bounds: list[float], sims: int, out: Path) -> list[str]:
    """Section 2 of POWER.md (the simulations; writes power_claims.csv): seeds needed and power at the planned
    seeds, per claim."""
    lines = [
        "",
        "## 2. Seeds needed and power at the planned seeds",
        "",
        "| task | claim | SESOI | sizing SD | d = SESOI/SD | n for 80% (t-test) | n for 80% (the rule) | "
        "power of the rule at planned n (one look) | group-sequential: power, stopped at look 1, expected n | "
        "group-sequential, no effect: expected n | effect with 80% power at planned n (rule, one look) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    out_rows = []
    seed = 0
    for task, cid, measure, direction in FAMILY:
        sd, _ = sizing[task][measure]
        sesoi = ENTROPY_SESOI if measure == "final_entropy" else 0.1 * base[task]
        d = sesoi / sd
        nt = n_t(d)
        # the rule's n: search upward from the t-test's n in steps (the rule is never more powerful)
        n_rule, pw = None, 0.0
        for n in sorted({nt, nt + 2, nt + 4, nt + 7, nt + 10, nt + 15, nt + 25, nt + 40}):
            seed += 1
            pw = rule_power(sd, sesoi, n, direction, sims, seed)
            if pw >= POWER:
                n_rule = n
                break
        npl = PLANNED[task]
        seed += 1
        p_pl = rule_power(sd, sesoi, npl, direction, sims, seed)
        seed += 1
        g_pw, g_stop, g_n = gsd_power(sd, sesoi, npl, direction, sims, seed, bounds)
        seed += 1
        _, _, g_n0 = gsd_power(sd, 0.0, npl, direction, sims, seed, bounds)
        # the effect the rule detects with 80% power at the planned n (t approximation, checked by simulation)
        eff = sd * (stats.t.ppf(1 - ALPHA_B / 2, npl - 1) + stats.t.ppf(POWER, npl - 1)) / np.sqrt(npl)
        seed += 1
        p_eff = rule_power(sd, eff, npl, direction, sims, seed)
        dig = 2 if measure == "final_entropy" else 0
        claim = {"a": "(a) stability: drawdown lower", "b": "(b) final return higher", "c": "(c) final entropy higher"}[
            cid
        ]
        lines.append(
            f"| {ENVS[task]} | {claim} | {sesoi:.{dig}f} | {sd:.{dig}f} | {d:.2f} | {nt} | "
            f"{n_rule if n_rule else f'> {nt + 40}'}{'' if n_rule else f' ({pw:.2f} at {nt + 40})'} | "
            f"{p_pl:.2f} | {g_pw:.2f}, {g_stop:.2f}, {g_n:.0f} | {g_n0:.0f} | "
            f"{eff:.{dig}f} (simulated power {p_eff:.2f}) |"
        )
        out_rows.append(
            [task, cid, measure, sesoi, sd, d, nt, n_rule or "", npl, p_pl, g_pw, g_stop, g_n, g_n0, eff, p_eff]
        )
        print(lines[-1], flush=True)
    with open(out / "power_claims.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "task",
                "claim",
                "measure",
                "sesoi",
                "sizing_sd",
                "d",
                "n_t",
                "n_rule",
                "n_planned",
                "power_planned",
                "power_gsd",
                "stop_look1",
                "expected_n_gsd",
                "expected_n_gsd_null",
                "effect_80",
                "power_effect_80",
            ]
        )
        w.writerows([[f"{x:.6g}" if isinstance(x, float) else x for x in r] for r in out_rows])
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sims", type=int, default=1000)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument(
        "--equivalence-only",
        action="store_true",
        help="rewrite the header and section 3 of OUT/POWER.md and keep its sections 1 and 2 as they are",
    )
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    kept = None
    if args.equivalence_only:
        import re

        old = (args.out / "POWER.md").read_text()
        args.sims = int(re.search(r"power\.py --sims (\d+)`", old).group(1))
        kept = old[old.index("## 1. ") : old.index("## 3. ")].rstrip("\n").split("\n")
    bounds = obf_bounds(ALPHA_B)
    lines = [
        "# Power analysis of the primary family (issue 35)",
        "",
        f"Command: `.venv/bin/python experiments/power.py --sims {args.sims}` (experiments/power.py; the measures are "
        "experiments/primary.py's); section 3 as amended on 2026-12-22 (PRIMARY.md, Amendments), rewritten by "
        "`experiments/power.py --equivalence-only`, which reruns no simulation and leaves sections 1 and 2 as they "
        "were. "
        "Written before any run of the primary study: see experiments/PRIMARY.md. "
        f"Family: {M} claims (3 per task), Holm over exactly them; the strictest Holm step is 0.05 / {M} = "
        f"{ALPHA_B:.4f}, so every power below is for that level (a lower bound: later Holm steps are looser). "
        "Differences are PC-PPO minus PPO, paired by seed.",
        "",
        "## 1. The committed variances",
        "",
        "| task | pairing (1M steps) | n | final return: mean diff, SD | final entropy: mean, SD | "
        "drawdown: mean, SD |",
        "|---|---|---|---|---|---|",
    ]
    sizing: dict[str, dict[str, tuple[float, str]]] = {}
    rows_csv = []
    for task in TASKS:
        sizing[task] = {}
        for label, folder, a, b, seeds in PAIRS[task]:
            d = pair_diffs(folder, a, b, seeds)
            cells = []
            for k in ("final_return", "final_entropy", "drawdown"):
                sd = float(d[k].std(ddof=1))
                cells.append(
                    f"{d[k].mean():+.{2 if k == 'final_entropy' else 0}f}, {sd:.{2 if k == 'final_entropy' else 0}f}"
                )
                rows_csv.append([task, label, k, len(d[k]), d[k].mean(), sd])
                if sd > sizing[task].get(k, (0.0, ""))[0]:
                    sizing[task][k] = (sd, label)
            lines.append(
                f"| {ENVS[task]} | {label} ([{folder}]({folder.split('/')[0]}/)) | {len(list(seeds))} | "
                + " | ".join(cells)
                + " |"
            )
    with open(args.out / "power.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["task", "pairing", "measure", "n", "mean_diff", "sd_diff"])
        w.writerows([[r[0], r[1], r[2], r[3], f"{r[4]:.6g}", f"{r[5]:.6g}"] for r in rows_csv])

    base = {}
    for task, (folder, name) in TUNED_PPO.items():
        base[task] = float(
            np.mean([measures(RES / folder / f"{name}_seed{s}.csv")["final_return"] for s in range(20, 30)])
        )
    lines += [
        "",
        "Sizing SD: the largest SD of a task's pairings (its row above). Smallest effect of interest (SESOI): 10% of "
        "the tuned PPO's mean final return on fresh seeds 20-29 (results/tuned_<task>) for return and drawdown "
        f"(Hopper {base['hopper']:.0f} -> {0.1 * base['hopper']:.0f}; HalfCheetah {base['halfcheetah']:.0f} -> "
        f"{0.1 * base['halfcheetah']:.0f}), {ENTROPY_SESOI} nats for entropy. Planned seeds per task: "
        f"{PLANNED['hopper']} (Hopper), {PLANNED['halfcheetah']} (HalfCheetah), in {LOOKS} looks at equal "
        f"shares of them (O'Brien-Fleming spending at level {ALPHA_B:.4f}: nominal sign-flip p thresholds "
        + ", ".join(f"{b:.5f}" for b in bounds)
        + "; non-binding futility stop at an interim look when the mean difference is not on the claimed side).",
    ]
    if kept is None:
        lines += section2(sizing, base, bounds, args.sims, args.out)
    else:  # sections 1 and 2 as the last full run wrote them (section 1's thresholds come from a randomised
        # integration, so a rerun may move their last digit)
        lines = [*lines[: lines.index("## 1. The committed variances")], *kept]

    lines += [
        "",
        "## 3. Equivalence",
        "",
        "TOST is read once per claim that is neither holds nor contradicted, at the look at which its task's runs "
        "stop, on the seeds of that look, at a level pre-allocated by look (PRIMARY.md, amendment of 2026-12-22): "
        f"0.1 x 0.05 / {M} = {ALPHA_EQ_INTERIM:.6f} at look 1 and at look 2, 0.8 x 0.05 / {M} = "
        f"{ALPHA_EQ_FINAL:.6f} at look 3 (the three sum to 0.05 / {M}; by the union bound the family's chance of any "
        'false "equivalent" stays <= 0.05 whatever the stopping). Each margin below is the one TOST reaches with '
        "80% power when the true difference is 0 (t approximation). **The study's reachable margin is the look-3 "
        f"column, at level {ALPHA_EQ_FINAL:.6f} on all the planned seeds**; the unamended level 0.05 / {M} is beside "
        "it for comparison, and the interim columns show why the early looks get little of the level: at a third or "
        "two thirds of the seeds the margin is wide at any level.",
        "",
        f"| task | measure | sizing SD | margin at look 3 ({ALPHA_EQ_FINAL:.6f}, all seeds) | as % of the tuned "
        f"PPO's return | at 0.05 / {M}, all seeds (unamended) | look-3 cost | look 2 ({ALPHA_EQ_INTERIM:.6f}, 2/3 "
        f"of the seeds) | look 1 ({ALPHA_EQ_INTERIM:.6f}, 1/3) | seeds for ±10% (return) or ±0.5 nats "
        "(entropy) at look 3's level |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task in TASKS:
        for _, measure, _ in CLAIMS:
            sd, _ = sizing[task][measure]
            npl = PLANNED[task]
            mg = tost_margin(sd, npl, ALPHA_EQ_FINAL)
            mg_b = tost_margin(sd, npl, ALPHA_B)
            m2 = tost_margin(sd, 2 * npl // LOOKS, ALPHA_EQ_INTERIM)
            m1 = tost_margin(sd, npl // LOOKS, ALPHA_EQ_INTERIM)
            want = ENTROPY_SESOI if measure == "final_entropy" else 0.1 * base[task]
            pct = "" if measure == "final_entropy" else f"{100 * mg / base[task]:.1f}%"
            dig = 2 if measure == "final_entropy" else 0
            lines.append(
                f"| {ENVS[task]} | {measure} | {sd:.{dig}f} | ±{mg:.{dig}f} | {pct} | ±{mg_b:.{dig}f} | "
                f"+{100 * (mg / mg_b - 1):.2f}% | ±{m2:.{dig}f} | ±{m1:.{dig}f} | "
                f"{tost_n(sd, want, ALPHA_EQ_FINAL)} |"
            )
    lines += [
        "",
        "Notes. The simulation draws normal differences; the committed differences are not far from normal at 10 "
        "seeds, and the sign-flip test is distribution-free under H0, so the type I error holds either way. Power "
        "is computed at the strictest Holm step (a lower bound per claim). The t-test column is the textbook "
        "figure; the rule's column is the one the study has to meet.",
    ]
    (args.out / "POWER.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
