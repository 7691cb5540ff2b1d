"""Figure conventions (issue 18): one colour per method, per-seed lines under the mean, x in millions of steps."""

from __future__ import annotations

import numpy as np

from proxrl.plotting import METHOD_COLORS, method_color, plot_metric


def test_one_colour_per_method():
    assert method_color("ppo") == method_color("ppo_8x256") == METHOD_COLORS["ppo"]
    assert method_color("pc-ppo") == method_color("pc-ppo_8x256") != method_color("ppo")
    assert method_color("pc-ppo k=0.1") == method_color("pc-ppo k=0.1")  # stable for unlisted names
    assert len(set(METHOD_COLORS.values())) == len(METHOD_COLORS)


def test_plot_draws_every_seed_and_the_mean_in_millions(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seen = {}
    real_close = plt.close

    def grab(fig):
        ax = fig.axes[0]
        seen["lines"] = [(ln.get_color(), ln.get_linewidth(), np.asarray(ln.get_xdata())) for ln in ax.get_lines()]
        seen["xlabel"], seen["ylabel"] = ax.get_xlabel(), ax.get_ylabel()
        real_close(fig)

    monkeypatch.setattr(plt, "close", grab)
    steps = np.arange(1, 11) * 100_000.0
    runs = {
        name: [{"global_step": steps, "entropy": np.linspace(1, 0, 10) + s} for s in range(3)]
        for name in ("ppo", "pc-ppo")
    }
    plot_metric(runs, "entropy", tmp_path / "e.png", "", "t", bin_steps=100_000)
    assert (tmp_path / "e.png").stat().st_size > 0
    assert "millions" in seen["xlabel"] and "nats" in seen["ylabel"]
    thin = [ln for ln in seen["lines"] if ln[1] < 1.0]
    thick = [ln for ln in seen["lines"] if ln[1] >= 2.0]
    assert len(thin) == 6 and len(thick) == 2  # 3 seeds x 2 methods, and one mean per method
    assert {c for c, _, _ in thick} == {METHOD_COLORS["ppo"], METHOD_COLORS["pc-ppo"]}
    assert max(x.max() for _, _, x in seen["lines"]) <= 1.0 + 1e-9  # x in millions of steps


def test_figures_leaves_the_tuned_studies_to_tuning_py_and_keeps_pc_ppo_red():
    """experiments/figures.py redraws every study but the two that experiments/tuning.py report draws (two tools
    writing one file would disagree), and the exploratory k sweep's bare labels map to PC-PPO's colours."""
    from experiments.figures import LABELS, studies

    found = studies()
    assert "tuned_halfcheetah/explore_logstd" in found and "halfcheetah_seeds" in found
    assert "tuned_hopper" not in found and "tuned_halfcheetah" not in found
    labels = LABELS["tuned_halfcheetah/explore_logstd"]
    assert method_color(labels["0.01"]) == METHOD_COLORS["pc-ppo"] != method_color(labels["0.001"])
    assert method_color("bonus") not in (METHOD_COLORS["ppo"], METHOD_COLORS["pc-ppo"])


def test_a_long_title_is_cut_so_its_suffix_stays_whole():
    from experiments.figures import _fit

    assert _fit("Short", ": entropy") == "Short: entropy"
    long = "Confirmation: PPO vs PC-PPO on HalfCheetah-v5, 1M steps, seeds 10-19"  # 68 characters
    cut = _fit(long, ": entropy")
    assert len(cut) == 70 and cut.endswith("...: entropy") and cut.startswith(long[:58])
    assert _fit(long) == long and _fit(long + "!!!") == long[:67] + "..."
