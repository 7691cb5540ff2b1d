"""experiments/verdicts.py recomputes claims from the committed CSVs: two of them checked by an independent route."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from experiments.verdicts import RESULTS, claims, evaluate


def _claim(text_start: str):
    return next(c for c in claims() if c.text.startswith(text_start))


def test_halfcheetah_1m_holds_and_matches_scipy():
    e = evaluate(_claim("HalfCheetah 1M: PC-PPO's return above"))
    a, b = e["a"], e["b"]
    assert len(a) == 10 and (a - b).mean() == pytest.approx(846, abs=1)
    r = stats.ttest_rel(a, b)
    assert e["v"]["p_t"] == pytest.approx(r.pvalue, rel=1e-9)
    ci = r.confidence_interval(0.95)
    assert e["v"]["ci"][0] <= ci.low + 1e-9 and e["v"]["ci"][1] >= ci.high - 1e-9  # the envelope holds the t-interval
    ref = stats.permutation_test((a - b,), np.mean, permutation_type="samples", n_resamples=np.inf).pvalue
    assert e["v"]["p_perm"] == pytest.approx(ref, rel=1e-9)
    assert e["new"] == "holds"


def test_five_seed_3m_claim_is_inconclusive_and_cartpole_is_at_the_ceiling():
    e = evaluate(_claim("HalfCheetah 3M: PC-PPO's return above"))
    assert len(e["a"]) == 5 and e["v"]["p_perm"] >= 0.0625 - 1e-12 and e["new"] == "inconclusive"
    c = evaluate(_claim("CartPole-v1"))
    assert c["new"].startswith("uninformative") and (RESULTS / "discrete" / "CartPole-v1").is_dir()


def test_sb3_replication_rows_agree_with_the_replications_own_report():
    """The SB3 claims, recomputed here, give the numbers experiments/sb3_replication.py wrote into its REPORT."""
    import re

    from experiments.verdicts import replications

    report = (RESULTS / "sb3" / "REPORT.md").read_text()
    stated = re.findall(r"([+-]\d+), 95% CI \[(-?\d+), (-?\d+)\], permutation p = (0\.\d+)", report)
    assert len(stated) == 2  # HalfCheetah, then Hopper
    rows = [evaluate(c) for c in replications() if c.measure == "return"]
    assert [c.folder for c in replications() if c.measure == "return"] == ["sb3/HalfCheetah-v5", "sb3/Hopper-v5"]
    for e, (diff, lo, hi, p) in zip(rows, stated, strict=True):
        v = e["v"]
        assert round(v["diff"]) == int(diff) and (round(v["ci"][0]), round(v["ci"][1])) == (int(lo), int(hi))
        assert v["p_perm"] == pytest.approx(float(p), abs=5e-4)
        assert e["new"] == "inconclusive" and len(e["a"]) == 10


@pytest.mark.parametrize("task", ["hopper", "halfcheetah"])
def test_tuned_rows_agree_with_the_tuning_report(task):
    """The tuned-baseline claims (Holm over two), recomputed here, give the numbers experiments/tuning.py wrote
    into results/tuned_<task>/REPORT.md; and the Holm p is twice the smaller p (two claims) by hand."""
    import re

    from experiments.verdicts import tuned_rows

    report = (RESULTS / f"tuned_{task}" / "REPORT.md").read_text()
    stated = re.findall(
        r"\| best pc-ppo above best (\w+) \| ([+-]\d+) \| \[(-?\d+), (-?\d+)\] \| (0\.\d+|1\.000) \| "
        r"(0\.\d+|1\.000) \| [^|]+ \| [^|]+ \| \*\*(\w+)\*\* \|",
        report,
    )
    rows = [r for r in tuned_rows() if r["folder"] == f"tuned_{task}"]
    assert [s[0] for s in stated] == ["ppo", "bonus"] and len(rows) == 2
    ps = sorted(r["v"]["p_perm"] for r in rows)
    holm_small, holm_large = min(1.0, 2 * ps[0]), max(min(1.0, 2 * ps[0]), ps[1])  # Holm with m = 2
    for r, (_, diff, lo, hi, p, p_holm, word) in zip(rows, stated, strict=True):
        v = r["v"]
        assert round(v["diff"]) == int(diff) and (round(v["ci"][0]), round(v["ci"][1])) == (int(lo), int(hi))
        assert v["p_perm"] == pytest.approx(float(p), abs=5e-4) and r["n"] == 10
        assert float(p_holm) == pytest.approx(holm_small if v["p_perm"] == ps[0] else holm_large, abs=5e-4)
        assert r["new"] in ("inconclusive", "inconclusive (Holm)") or float(p_holm) < 0.05
        assert r["new"].split()[0] == word  # the same verdict in both files


def test_rule_reports_section_is_replaced_in_place_and_keeps_what_follows(tmp_path):
    """experiments/rule_report.py run again replaces its own section only: a section written by hand after it stays."""
    from experiments.rule_report import SECTION, write_section

    report = tmp_path / "REPORT.md"
    write_section(report, [SECTION, "", "old numbers"])
    assert report.read_text() == f"{SECTION}\n\nold numbers\n"
    report.write_text("# Study\n\nintro\n\n" + report.read_text() + "\n## What it shows\n\nby hand\n")
    write_section(report, [SECTION, "", "new numbers"])
    text = report.read_text()
    assert text == f"# Study\n\nintro\n\n{SECTION}\n\nnew numbers\n\n## What it shows\n\nby hand\n"
    write_section(report, [SECTION, "", "new numbers"])
    assert report.read_text() == text  # idempotent
    (tmp_path / "B.md").write_text("# B\n\n## Under the one rule, again\n\nx\n")  # a heading it only prefixes
    write_section(tmp_path / "B.md", [SECTION, "", "y"])
    assert (tmp_path / "B.md").read_text().endswith(f"again\n\nx\n\n{SECTION}\n\ny\n")
