"""experiments/primary.py and experiments/power.py (issue 35): the stability measure, the looks' boundaries and
the committed variances the power analysis starts from."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from experiments.power import obf_bounds, pair_diffs
from experiments.primary import max_drawdown, smoothed_return


def test_smoothed_return_and_drawdown_by_hand():
    steps = np.arange(1, 11) * 50.0  # 50, 100, ..., 500
    rets = np.array([0, 10, 20, np.nan, 40, 10, 10, 60, 50, 50], float)
    t, s = smoothed_return(steps, rets, window=100)
    # at step t the mean of the finite returns logged in (t - 100, t]
    by_hand = []
    for ti in steps:
        if ti < 100:
            continue
        m = (steps > ti - 100) & (steps <= ti) & np.isfinite(rets)
        by_hand.append(rets[m].mean())
    assert np.allclose(t, steps[steps >= 100]) and np.allclose(s, by_hand)
    best = np.maximum.accumulate(np.array(by_hand))
    assert max_drawdown(steps, rets, window=100) == pytest.approx(float((best - by_hand).max()))
    assert max_drawdown(steps, np.arange(10.0), window=100) == 0.0  # a rising curve never falls


def test_obrien_fleming_bounds_are_the_same_in_every_run():
    """PRIMARY.md's amendment of 2026-12-22 09:40 UTC: the normal integrals use a fixed seed, so the
    thresholds are the same bits in every call (unseeded, look 3's moved in the fifth digit)."""
    a, b = obf_bounds(0.05 / 6, 3), obf_bounds(0.05 / 6, 3)
    assert a == b
    assert [f"{a[0]:.1e}", f"{a[1]:.5f}", f"{a[2]:.5f}"] == ["4.9e-06", "0.00123", "0.00788"]


def test_obrien_fleming_bounds_spend_what_the_spending_function_says():
    alpha, looks = 0.05, 3
    p = obf_bounds(alpha, looks)
    c = stats.norm.ppf(1 - np.array(p) / 2)
    rng = np.random.default_rng(0)
    inc = rng.normal(size=(400_000, looks)) * np.sqrt(1 / looks)
    z = np.cumsum(inc, axis=1) / np.sqrt(np.arange(1, looks + 1) / looks)  # Brownian motion at t = k / looks
    crossed = np.abs(z) > c
    first = np.where(crossed.any(axis=1), crossed.argmax(axis=1), looks)
    z_a = stats.norm.ppf(1 - alpha / 2)
    for k in range(looks):
        spent = 2 - 2 * stats.norm.cdf(z_a / np.sqrt((k + 1) / looks))
        assert np.mean(first <= k) == pytest.approx(spent, abs=0.0015)
    assert p[0] < p[1] < p[2] < alpha


def test_the_sds_the_issue_quotes_come_from_the_committed_csvs():
    assert pair_diffs("hopper", "pc-ppo", "ppo", range(10))["final_return"].std(ddof=1) == pytest.approx(580, abs=2)
    hc = [
        pair_diffs(f, "pc-ppo", "ppo", s)["final_return"].std(ddof=1)
        for f, s in (("halfcheetah_seeds", range(10)), ("confirm_halfcheetah_1m", range(10, 20)))
    ]
    assert hc == pytest.approx([785, 984], abs=2)


def _fake_run(path, level: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    steps = np.arange(1, 489) * 2048
    with open(path, "w") as fh:
        fh.write("global_step,episodic_return,entropy\n")
        for s in steps:
            fh.write(f"{s},{level * s / steps[-1]},1.0\n")


def test_two_stage_selection_writes_the_stage2_spec_and_three_final_blocks(tmp_path, monkeypatch):
    import experiments.primary as P
    from proxrl.runsets.sweep import configurations, load_spec

    monkeypatch.setattr(P, "OUT", tmp_path / "primary")
    monkeypatch.setattr(P, "SPECS", tmp_path)
    tun = tmp_path / "primary" / "hopper" / "tuning"
    best = {"ppo": (1e-3, -1.0), "pc-ppo": (1e-4, 0.5)}
    for method in P.METHODS:
        for lr, ls in P.GRID:
            for seed in P.TUNING_SEEDS:
                _fake_run(
                    tun / f"{P.stage1_stem(method, lr, ls)}_seed{seed}.csv", 2000 + 500 * ((lr, ls) == best[method])
                )
    chosen = P.cmd_select1("hopper")
    assert chosen == best
    spec = load_spec(P.stage2_spec("hopper"))
    cfgs = configurations(spec)
    assert len(cfgs) == 8 and spec["seeds"] == P.TUNING_SEEDS
    assert all(c["ppo.learning_rate"] == best[c["algo"]][0] for c in cfgs)
    # stage 2: every candidate ties with the stage-1 configuration but PC-PPO's k 0.03 / decay 0.999, 2 above
    for cands in P._stage2_candidates("hopper").values():
        for ov, stem in cands[1:]:
            win = ov.get("proximity.k") == 0.03 and ov.get("proximity.decay") == 0.999
            for seed in P.TUNING_SEEDS:
                _fake_run(tun / f"{stem}_seed{seed}.csv", 2500 + (2 if win else 0.5))
    chosen2 = P.cmd_select2("hopper")
    assert chosen2["pc-ppo"]["proximity.k"] == 0.03 and "ppo.ent_coef" not in chosen2["ppo"]
    looks = [load_spec(P.final_block_spec("hopper", k)) for k in (1, 2, 3)]
    assert [lk["seeds"][0] for lk in looks] == [100, 166, 232] and sum(len(lk["seeds"]) for lk in looks) == 198
    assert len(configurations(looks[0])) == 2


def test_family_decisions_look_order_futility_recycling_and_equivalence():
    import experiments.primary as P

    rng = np.random.default_rng(1)
    n = [6, 12, 16]  # exact sign-flip tests (n <= 16): quick
    big = rng.normal(3.0, 1.0, 16)  # far above 0: passes at look 2 (look 1's threshold is out of reach)
    wrong = rng.normal(-1.0, 1.0, 16)  # below 0 on a claim whose paper side is above: futile at look 1
    null = np.tile([0.3, -0.28], 8)  # mean +0.01 at every look: never futile, never significant, within ±1
    diffs = {
        ("hopper", "b"): [big[:k] for k in n],
        ("hopper", "c"): [wrong[:k] for k in n],
        ("halfcheetah", "b"): [null[:k] for k in n],
    }
    dec = P.family_decisions(diffs, {k: 1.0 for k in diffs})
    assert dec[("hopper", "b")]["verdict"] == "holds" and dec[("hopper", "b")]["look"] == 2
    assert dec[("hopper", "c")]["verdict"].startswith("inconclusive (stopped for futility)")
    assert dec[("hopper", "c")]["look"] == 1
    assert dec[("halfcheetah", "b")]["verdict"] == "equivalent"
    # the open claim got a share of the decided claim's level (graphical Holm): above 0.05 / 6
    assert dec[("halfcheetah", "b")]["level"] > 0.05 / 6


def test_report_reads_the_complete_blocks_only(tmp_path):
    import experiments.primary as P

    out = tmp_path / "primary"
    first = P.blocks("hopper")[0]
    for s in first:
        for m, lvl in (("ppo", 2000), ("pc-ppo", 1500)):
            _fake_run(out / "hopper" / f"{m}_seed{s}.csv", lvl + s)
    assert P.looks_taken("hopper", out) == 1 and P.looks_taken("halfcheetah", out) == 0
    text = "\n".join(P.cmd_report(out))
    # every Hopper claim is stopped for futility at look 1 (no difference on the paper's side), so its runs stop
    # there and TOST is read at look 1's level: the return (-475 on every seed, margin ~200) fails it; drawdown and
    # entropy (0 on every seed) pass it
    assert "| Hopper-v5 | (b) final_return | 66 | 1 |" in text
    assert "| 1 (look 1, 66, 0.000833) | **inconclusive (stopped for futility)** |" in text
    assert text.count("| 0 (look 1, 66, 0.000833) | **equivalent** |") == 2
    assert "- Hopper-v5: the runs stop at look 1; TOST read there." in text
    assert text.count("**pending**") == 3  # HalfCheetah has no complete block
    assert (
        "Hopper-v5, spread across 66 seeds: IQR ratio" in text and "HalfCheetah-v5, evaluation return: pending" in text
    )


def test_rest_specs_list_exactly_the_runs_not_committed(tmp_path):
    import experiments.primary as P
    from proxrl.runsets.sweep import configurations, load_spec

    spec = P.SPEC1["hopper"]["ppo"]
    dest = tmp_path / "tuning"
    dest.mkdir()
    cells = configurations(load_spec(spec))
    done = {
        (P.stage1_stem("ppo", c["ppo.learning_rate"], c["policy.log_std_init"]), s) for c in cells[:2] for s in (5, 6)
    }
    done.add((P.stage1_stem("ppo", cells[2]["ppo.learning_rate"], cells[2]["policy.log_std_init"]), 9))
    for stem, s in done:
        (dest / f"{stem}_seed{s}.csv").write_text("global_step\n")
    want = {
        (P.stage1_stem("ppo", c["ppo.learning_rate"], c["policy.log_std_init"]), s) for c in cells for s in range(5, 10)
    }
    got = set()
    for rest in P.rest_specs(spec, "ppo", dest, tmp_path / "specs"):
        r = load_spec(rest)
        assert r["base"]["algo"] == "ppo" and r["base"]["env"] == "Hopper-v5"
        for c in configurations(r):
            got |= {(P.stage1_stem("ppo", c["ppo.learning_rate"], c["policy.log_std_init"]), s) for s in r["seeds"]}
    assert got == want - done and len(got) == 35 - 5


# ---- TOST by look (PRIMARY.md, amendment of 2026-12-22 on futility and equivalence) ------------------------------


def _margin_for(d: np.ndarray, p: float) -> float:
    """The equivalence margin at which TOST of the paired differences ``d`` gives exactly ``p``."""
    from scipy.optimize import brentq

    from proxrl.analysis import tost

    return brentq(lambda m: tost(d, np.zeros_like(d), m) - p, 1e-9, 1e3, xtol=1e-14, rtol=1e-14)


# mean ~0, mixed signs: the interval holds 0, so no look decides them; the sign of the mean sets futility
_NEAR0 = np.array([0.3, -0.28, 0.25, -0.31, 0.22, -0.2, 0.35, -0.33, 0.18, -0.21, 0.29, -0.27, 0.24, -0.26, 0.3, -0.26])


def test_tost_levels_are_pre_allocated_shares_of_a_claims_level():
    import experiments.primary as P

    claim = 0.05 / 6
    assert pytest.approx(claim, rel=1e-15) == P.ALPHA_EQ_CLAIM
    assert pytest.approx((0.1 * claim, 0.1 * claim, 0.8 * claim), rel=1e-15) == P.ALPHA_EQ
    assert P.ALPHA_EQ[0] == P.ALPHA_EQ[1] == P.ALPHA_EQ_INTERIM and P.ALPHA_EQ[2] == P.ALPHA_EQ_FINAL
    assert len(P.ALPHA_EQ) == P.LOOKS and sum(P.ALPHA_EQ) == pytest.approx(claim, rel=1e-12)


def test_a_task_stopped_at_look_1_reads_tost_there_at_the_interim_level():
    import experiments.primary as P

    lo = P.ALPHA_EQ_INTERIM
    # every Hopper claim stopped for futility at look 1 (6 seeds: no sign-flip p below 2/64), so its runs stop there
    da, db, dc = _NEAR0[:6] + 0.02, _NEAR0[:6] - 0.02, _NEAR0[:6] - 0.05  # (a)'s paper side is below 0
    up = np.abs(_NEAR0[:6]) + 0.1  # HalfCheetah (b): above 0, not significant at 6 seeds: open, its task goes on
    diffs = {("hopper", "a"): [da], ("hopper", "b"): [db], ("hopper", "c"): [dc], ("halfcheetah", "b"): [up]}
    sesoi = {
        ("hopper", "a"): _margin_for(da, 0.9 * lo),  # below the look's level: equivalent
        ("hopper", "b"): _margin_for(db, 1.1 * lo),  # just above it: inconclusive ...
        ("hopper", "c"): _margin_for(dc, 0.9 * P.ALPHA_EQ_FINAL),  # ... and so is this, equivalent only at look 3's
        ("halfcheetah", "b"): 1e3,
    }
    dec = P.family_decisions(diffs, sesoi)
    for cid in "abc":
        r = dec[("hopper", cid)]
        assert r["look"] == 1 and r["stop_look"] == 1 and r["tost_look"] == 1 and r["tost_seeds"] == 6
        assert r["tost_level"] == lo
    assert dec[("hopper", "a")]["verdict"] == "equivalent"
    assert dec[("hopper", "a")]["p_tost"] == pytest.approx(0.9 * lo, rel=1e-6)
    assert dec[("hopper", "b")]["verdict"] == "inconclusive (stopped for futility)"
    assert dec[("hopper", "c")]["verdict"] == "inconclusive (stopped for futility)"
    # HalfCheetah's runs go on: no TOST at an interim look, even with a margin that TOST would pass
    hc = dec[("halfcheetah", "b")]
    assert hc["verdict"] == "open" and "p_tost" not in hc and "stop_look" not in hc
    # the runs stopped: the same data read again give the same single reading
    again = P.family_decisions(diffs, sesoi)
    assert {k: (r["verdict"], r.get("p_tost")) for k, r in again.items()} == {
        k: (r["verdict"], r.get("p_tost")) for k, r in dec.items()
    }


def test_a_futile_claim_of_a_task_that_goes_on_is_read_once_at_look_3_on_all_its_seeds():
    import experiments.primary as P

    n = [6, 12, 16]
    wrong = _NEAR0 - 0.03  # (b): mean below 0 at look 1: stopped for futility there
    near = _NEAR0 + 0.01  # (c): mean above 0 at every look: open to the last look, never decided
    d_a = _NEAR0 - 0.02  # (a), whose paper side is below 0: mean below 0 at every look: open, never decided
    full = {("hopper", "a"): d_a, ("hopper", "b"): wrong, ("hopper", "c"): near}
    sesoi = {
        ("hopper", "a"): _margin_for(d_a, 0.5 * (P.ALPHA_EQ_FINAL + P.ALPHA_EQ_CLAIM)),  # 0.05/6 would pass it
        ("hopper", "b"): _margin_for(wrong, 0.9 * P.ALPHA_EQ_FINAL),  # on all 16 seeds, under look 3's level
        ("hopper", "c"): _margin_for(near, 0.9 * P.ALPHA_EQ_FINAL),
    }
    assert all(d_a[:k].mean() < 0 for k in n) and all(near[:k].mean() > 0 for k in n) and wrong[:6].mean() < 0
    readings: dict = {}
    for k in (1, 2, 3):  # the report after each look, on the cumulative seeds then at hand
        dec = P.family_decisions({key: [d[:m] for m in n[:k]] for key, d in full.items()}, sesoi)
        assert dec[("hopper", "b")]["look"] == 1
        if k < 3:  # the task goes on: (b) stays stopped for futility, its TOST not read yet
            assert dec[("hopper", "b")]["verdict"] == "inconclusive (stopped for futility)"
            assert [r["verdict"] for key, r in dec.items() if key != ("hopper", "b")] == ["open", "open"]
        for key, r in dec.items():
            if "p_tost" in r:
                readings.setdefault(key, []).append((k, r["tost_look"], r["tost_seeds"], r["tost_level"]))
    # TOST read exactly once per claim, at look 3 (where the task's runs stop), on its 16 seeds, at 0.8 x 0.05/6
    assert readings == {key: [(3, 3, 16, P.ALPHA_EQ_FINAL)] for key in full}
    assert dec[("hopper", "b")]["verdict"] == "equivalent"  # futility ended its efficacy reading, not its TOST
    assert dec[("hopper", "c")]["verdict"] == "equivalent"
    # TOST p between 0.8 x 0.05/6 and 0.05/6: equivalent under a 0.05/6-only level, not under look 3's
    assert P.ALPHA_EQ_FINAL < dec[("hopper", "a")]["p_tost"] < P.ALPHA_EQ_CLAIM
    assert dec[("hopper", "a")]["verdict"] == "inconclusive"


def test_family_decisions_refuses_looks_the_design_does_not_have():
    import experiments.primary as P

    d = _NEAR0[:6]
    with pytest.raises(ValueError, match="different numbers of looks"):
        P.family_decisions({("hopper", "a"): [d], ("hopper", "b"): [d, d]}, {("hopper", "a"): 1, ("hopper", "b"): 1})
    with pytest.raises(ValueError, match="the design has 3"):
        P.family_decisions({("hopper", "b"): [d] * 4}, {("hopper", "b"): 1.0})
