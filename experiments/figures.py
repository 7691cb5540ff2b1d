"""Every study's figures redrawn from its committed CSVs (issue 18's figure conventions).

    .venv/bin/python experiments/figures.py            # all studies
    .venv/bin/python experiments/figures.py --only halfcheetah_seeds robustness

Each figure draws every seed as a thin line under the mean band (``proxrl.plotting.plot_metric``), one colour
per method across the project (``proxrl.plotting.method_color``; a study's bare sweep labels such as ``0.01``
are renamed to the method they are, e.g. ``ppo-ent0.01``), the x axis in millions of environment steps and
the entropy in nats summed over action dimensions. ``results/robustness/heatmap.png`` becomes the paired
difference PC-PPO - PPO per cell with the rule's 95% interval and permutation p (docs/statistics.md), on a
diverging colour scale fitted to the cells. results/tasks has no per-run CSVs committed (runs.csv only), so its
curves are not redrawn here, nor results/aggregate's (four tasks: experiments/aggregate.py draws its profile);
results/tuned_hopper's and tuned_halfcheetah's are drawn by
``experiments/tuning.py report``.
"""

from __future__ import annotations

import argparse
import csv
import re
from pathlib import Path

import numpy as np

from proxrl.analysis import read_metrics, verdict
from proxrl.plotting import plot_metric

RESULTS = Path(__file__).resolve().parent.parent / "results"
_SEED = re.compile(r"^(?P<method>.+)_seed(?P<seed>\d+)\.csv$")

# study -> {file label: method name}; files not listed keep their label
LABELS: dict[str, dict[str, str]] = {
    "halfcheetah_bonus": {"0.01": "ppo-ent0.01", "0.001": "ppo-ent0.001"},
    "halfcheetah_long_bonus": {"0.01": "ppo-ent0.01"},
    "bonus_variance_hopper": {c: f"ppo-ent{c}" for c in ("0.01", "0.03", "0.1")},
    "k_sensitivity": {k: f"pc-ppo k={k}" for k in ("0.001", "0.003", "0.03", "0.1")},
    "decay_sensitivity": {d: f"pc-ppo decay={d}" for d in ("0.9", "0.999")},
    "new_statistics": {s: f"pc-ppo {s}" for s in ("value_variance", "marginal_action_entropy")},
    "placebo_halfcheetah": {"log_std_contrast": "placebo"},
    "placebo_drift_halfcheetah": {"linear_drift": "placebo-drift"},
    "tuned_halfcheetah/explore_logstd": {"0.01": "pc-ppo", "0.001": "pc-ppo k=0.001"},
}
# study -> (reward figure, entropy figure); None: not drawn
FILES: dict[str, tuple[str, str | None]] = {
    "hopper": ("fig1_reward.png", "fig2_entropy.png"),
    "discrete/CartPole-v1": ("fig1_reward.png", "fig2_entropy.png"),
    "discrete/Acrobot-v1": ("fig1_reward.png", "fig2_entropy.png"),
    "ppo_hopper": ("curves.png", None),
}
ORDER = ["ppo", "pc-ppo"]


def load_groups(folder: Path) -> dict[str, list[dict[str, np.ndarray]]]:
    """``<method>_seed<s>.csv`` files of ``folder`` as {method: [metrics by seed]}, PPO first, then PC-PPO."""
    found: dict[str, list[tuple[int, Path]]] = {}
    for p in folder.glob("*_seed*.csv"):
        m = _SEED.match(p.name)
        if m:
            found.setdefault(m["method"], []).append((int(m["seed"]), p))
    names = sorted(found, key=lambda n: (ORDER.index(n) if n in ORDER else len(ORDER), n))
    return {n: [read_metrics(p) for _, p in sorted(found[n])] for n in names}


def title_of(folder: Path) -> str:
    """The study's REPORT title (its first line)."""
    first = (folder / "REPORT.md").read_text().splitlines()[0]
    return first.lstrip("# ").strip()


def _fit(title: str, suffix: str = "", width: int = 70) -> str:
    """``title + suffix`` in at most ``width`` characters (what a figure's title line holds): the title is cut
    with "..." so the suffix stays whole."""
    room = width - len(suffix)
    return (title if len(title) <= room else title[: room - 3] + "...") + suffix


def study_figures(study: str) -> list[Path]:
    """Redraw a study's reward and entropy figures; returns the files written."""
    folder = RESULTS / study
    groups = load_groups(folder)
    labels = LABELS.get(study, {})
    reward, entropy = FILES.get(study, ("reward.png", "entropy.png"))
    title = title_of(folder)
    plot_metric(groups, "episodic_return", folder / reward, "episodic return", _fit(title), labels=labels)
    out = [folder / reward]
    unit = "policy entropy (nats, one categorical action)" if study.startswith("discrete/") else ""
    if entropy:
        plot_metric(groups, "entropy", folder / entropy, unit, _fit(title, ": entropy"), labels=labels)
        out.append(folder / entropy)
    if (folder / "fig3_entropy_bonus.png").exists():  # made by `proxrl reproduce`: the bonus runs against PPO
        bonus = {m: r for m, r in groups.items() if m == "ppo" or m.startswith("ppo-ent")}
        if "log_std" in groups["ppo"][0]:
            plot_metric(
                bonus,
                "log_std",
                folder / "fig3_entropy_bonus.png",
                "mean log-std of the policy",
                _fit(title, ": entropy bonus vs none (mean log-std)"),
                labels=labels,
            )
        else:
            bonus |= {m: r for m, r in groups.items() if m.startswith("pc-")}
            plot_metric(
                bonus,
                "entropy",
                folder / "fig3_entropy_bonus.png",
                unit,
                _fit(title, ": entropy bonus vs PC-PPO"),
                labels=labels,
            )
        out.append(folder / "fig3_entropy_bonus.png")
    return out


def robustness_heatmap(path: Path = RESULTS / "robustness" / "heatmap.png") -> Path:
    """PC-PPO - PPO per (learning rate, initial log-std) cell: paired mean difference, the rule's 95% interval
    and permutation p, on a diverging scale centred at 0 and fitted to the cells' largest |difference|."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(RESULTS / "robustness" / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    lrs = sorted({float(r["learning_rate"]) for r in rows})
    lss = sorted({float(r["log_std_init"]) for r in rows})
    diff = np.full((len(lrs), len(lss)), np.nan)
    text = [["" for _ in lss] for _ in lrs]
    for i, lr in enumerate(lrs):
        for j, ls in enumerate(lss):
            cell = [r for r in rows if float(r["learning_rate"]) == lr and float(r["log_std_init"]) == ls]
            by = {
                m: {int(r["seed"]): float(r["final_return"]) for r in cell if r["method"] == m}
                for m in ("pc-ppo", "ppo")
            }
            seeds = sorted(set(by["pc-ppo"]) & set(by["ppo"]))
            v = verdict(np.array([by["pc-ppo"][s] for s in seeds]), np.array([by["ppo"][s] for s in seeds]))
            diff[i, j] = v["diff"]
            text[i][j] = (
                f"{v['diff']:+.0f}\n[{v['ci'][0]:.0f}, {v['ci'][1]:.0f}]\np = {v['p_perm']:.2f}, n = {len(seeds)}"
            )
    vmax = float(np.nanmax(np.abs(diff)))
    fig, ax = plt.subplots(figsize=(7, 5))
    im = ax.imshow(diff, cmap="RdBu_r", vmin=-vmax, vmax=vmax, origin="lower")
    for i in range(len(lrs)):
        for j in range(len(lss)):
            dark = abs(diff[i, j]) > 0.6 * vmax
            ax.text(j, i, text[i][j], ha="center", va="center", fontsize=8, color="white" if dark else "black")
    ax.set_xticks(range(len(lss)), [f"{x:g}" for x in lss])
    ax.set_yticks(range(len(lrs)), [f"{x:g}" for x in lrs])
    ax.set_xlabel("initial log-std")
    ax.set_ylabel("learning rate")
    ax.set_title("Hopper-v5: PC-PPO − PPO final return, paired by seed\n(95% t/BCa envelope; exact sign-flip p)")
    fig.colorbar(im, ax=ax, label="PC-PPO − PPO final return")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def studies() -> list[str]:
    """Every results folder with per-seed CSVs and a REPORT.md (not bench, sb3 or tasks)."""
    out = []
    for d in sorted(RESULTS.rglob("REPORT.md")):
        folder = d.parent
        rel = folder.relative_to(RESULTS).as_posix()
        if rel.split("/")[0] in ("bench", "sb3", "tasks", "aggregate") or not any(folder.glob("*_seed*.csv")):
            continue
        if rel in ("tuned_hopper", "tuned_halfcheetah"):  # experiments/tuning.py report draws these
            continue
        out.append(rel)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="*", default=None, help="study folders under results/ (and/or 'robustness')")
    args = ap.parse_args()
    todo = args.only if args.only else [*studies(), "robustness"]
    for study in todo:
        written = [robustness_heatmap()] if study == "robustness" else study_figures(study)
        for p in written:
            print(f"wrote {p.relative_to(RESULTS.parent)}")


if __name__ == "__main__":
    main()
