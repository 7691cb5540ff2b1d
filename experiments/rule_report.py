"""Apply the one verdict rule (docs/statistics.md) to a results folder and append the verdicts to its REPORT.md.

    .venv/bin/python experiments/rule_report.py --dir results/confirm_halfcheetah_1m --a pc-ppo --b ppo \\
        --seeds 10-19 --spec-commit <hash>

Reads DIR/<method>_seed<s>.csv for the two methods and the seeds; primary outcome: final return (mean episodic
return over the last 100k steps), claim "A above B"; secondary: final entropy (nats, summed over action
dimensions, mean of the last 20 iterations). Writes DIR/verdict.csv (one row per seed: both methods' final
return and entropy) and, unless --no-append, replaces or adds the section "## Under the one rule" of DIR/REPORT.md.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from proxrl.analysis import final_entropy, final_return, format_verdict, read_metrics, verdict

SECTION = "## Under the one rule"


def write_section(report: Path, lines: list[str], heading: str = SECTION) -> None:
    """Put ``lines`` (starting with ``heading``) in ``report``: in place of an earlier ``heading`` section (up to
    the next ``## `` heading, so a section written by hand after it is kept), else at the end; the script can
    be run again."""
    text = report.read_text() if report.exists() else ""
    block = "\n".join(lines) + "\n"
    padded = "\n" + text  # padded[i + 1] is text[i]
    at = padded.find("\n" + heading + "\n")  # the heading as a whole line, not a prefix of another one
    if at < 0:
        report.write_text(text + ("\n" if text else "") + block)
        return
    nxt = padded.find("\n## ", at + 1)
    head, tail = text[:at].rstrip(), (text[nxt:] if nxt >= 0 else "")
    report.write_text((head + "\n\n" if head else "") + block + ("\n" + tail if tail else ""))


def parse_seeds(text: str) -> list[int]:
    """``"10-19"`` or ``"0,1,2"`` (or a mix, ``"0-4,7"``) as a list of ints."""
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            lo, hi = part.split("-")
            out += list(range(int(lo), int(hi) + 1))
        elif part:
            out.append(int(part))
    return out


def finals(folder: Path, method: str, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Final return and final entropy of ``folder/<method>_seed<s>.csv`` for each seed."""
    ret, ent = [], []
    for s in seeds:
        m = read_metrics(folder / f"{method}_seed{s}.csv")
        ret.append(final_return(m["global_step"], m["episodic_return"]))
        ent.append(final_entropy(m["entropy"]))
    return np.array(ret), np.array(ent)


def rule_section(folder: Path, a: str, b: str, seeds: list[int], direction: int, spec_commit: str) -> list[str]:
    """The REPORT section: the verdicts on final return and final entropy, and the rule's numbers."""
    ra, ea = finals(folder, a, seeds)
    rb, eb = finals(folder, b, seeds)
    with open(folder / "verdict.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["seed", f"{a}_final_return", f"{b}_final_return", f"{a}_final_entropy", f"{b}_final_entropy"])
        for row in zip(seeds, ra, rb, ea, eb, strict=True):
            w.writerow([row[0], *(f"{x:.6g}" for x in row[1:])])
    vr = verdict(ra, rb, direction=direction, margin=0.1 * abs(rb.mean()))
    ve = verdict(ea, eb, direction=1, margin=0.5)
    lines = [
        SECTION,
        "",
        f"Rule: docs/statistics.md. Seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} pairs, paired by seed)."
        + (
            f" Spec and this analysis command committed before the runs started: commit {spec_commit}."
            if spec_commit
            else ""
        ),
        f"Command: `.venv/bin/python experiments/rule_report.py --dir {folder} --a {a} --b {b} "
        f"--seeds {seeds[0]}-{seeds[-1]}" + (f" --spec-commit {spec_commit}" if spec_commit else "") + "`",
        "",
        f"- **Primary: final return, {a} {'above' if direction > 0 else 'below'} {b}** ({a} {ra.mean():.0f}, "
        f"{b} {rb.mean():.0f}): {format_verdict(vr)}.",
        f"- Secondary: final entropy (nats, summed over action dimensions), {a} above {b} ({ea.mean():.2f} vs "
        f"{eb.mean():.2f}): {format_verdict(ve, 2)}.",
        f"- {a} higher on {int((ra > rb).sum())} of {len(seeds)} seeds; per-seed numbers in verdict.csv.",
    ]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dir", required=True)
    ap.add_argument("--a", required=True, help="the method claimed better")
    ap.add_argument("--b", required=True, help="the reference method")
    ap.add_argument("--seeds", required=True, help='e.g. "10-19"')
    ap.add_argument("--direction", type=int, default=1, choices=[1, -1])
    ap.add_argument("--spec-commit", default="", help="the commit that pre-registered the spec")
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args()
    folder = Path(args.dir)
    lines = rule_section(folder, args.a, args.b, parse_seeds(args.seeds), args.direction, args.spec_commit)
    print("\n".join(lines))
    if not args.no_append:
        write_section(folder / "REPORT.md", lines)


if __name__ == "__main__":
    main()
