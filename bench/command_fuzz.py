"""A fuzz of every subcommand (issue 34): train, resume, eval, plot, sweep, reproduce and summarize under bad input.

Each command line runs in this process through ``proxrl.cli.main`` (tyro's parse, the checks, the one error
path), with the work itself replaced by a sentinel: training (``proxrl.train.train``), a run set
(``run_units`` of sweep and reproduce) and an evaluation (loading the run). Each case is expected either
refused (the default) or valid, and is counted as

* **refused**: a non-zero exit with a message (proxrl's one ``proxrl: error:`` line, or tyro's usage box);
* **valid**: a valid case that reached its work, or finished with exit 0;
* **traceback**: an exception left ``main`` (other than a usage error's SystemExit), or "Traceback" printed;
* **hang**: a case expected refused that reached its work (it would have trained, run a set or evaluated:
  what hung in the issue), or any case still running after ``--timeout`` seconds;
* **silent acceptance**: a case expected refused that exited 0.

The train cases are those of bench/reliability.py's CLI fuzz; the others are this file's.

    .venv/bin/python bench/command_fuzz.py --out /tmp/command_fuzz.json
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import json
import signal
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

BAD_INTS = ("-1", "0", "abc", "1.5", "nan", "99999999999999")
"""Values for an integer flag that must be at least 1."""
SPEC = '[base]\nenv = "CartPole-v1"\ntotal_steps = 128\nnum_envs = 2\n"ppo.num_steps" = 64\n'
SPECS = {
    "binary.toml": b"\x89PNG\r\n\x1a\n\x00\xff\xfe",
    "empty.toml": b"",
    "blank.toml": b"\n# nothing\n",
    "only_seeds.toml": b"seeds = [0, 1]\n",
    "latin1.toml": 'name = "caf\xe9"\n'.encode("latin-1") + SPEC.encode(),
    "seeds_a.toml": b'seeds = "a"\n' + SPEC.encode(),
    "seeds_empty.toml": b"seeds = []\n" + SPEC.encode(),
    "seeds_negative.toml": b"seeds = [-1]\n" + SPEC.encode(),
    "seeds_float.toml": b"seeds = [0.5]\n" + SPEC.encode(),
    "seeds_bool.toml": b"seeds = [true]\n" + SPEC.encode(),
    "seeds_repeat.toml": b"seeds = [1, 1]\n" + SPEC.encode(),
    "seeds_huge.toml": b"seeds = [4294967296]\n" + SPEC.encode(),
    "name_int.toml": b"name = 5\n" + SPEC.encode(),
    "name_slash.toml": b'name = "a/b"\n' + SPEC.encode(),
    "name_blank.toml": b'name = "  "\n' + SPEC.encode(),
    "base_int.toml": b"base = 5\n",
    "grid_scalar.toml": SPEC.encode() + b'[grid]\nalgo = "ppo"\n',
    "grid_empty_list.toml": SPEC.encode() + b"[grid]\nalgo = []\n",
    "grid_bad_value.toml": SPEC.encode() + b'[grid]\nalgo = ["sac"]\n',
    "unknown_key.toml": b"nmae = 1\n" + SPEC.encode(),
    "unknown_field.toml": b'[base]\nenv = "CartPole-v1"\ntotl_steps = 128\n',
    "field_type.toml": b'[base]\nenv = "CartPole-v1"\ntotal_steps = "many"\n',
    "field_negative.toml": b'[base]\nenv = "CartPole-v1"\ntotal_steps = -5\n',
    "field_nan.toml": b'[base]\nenv = "CartPole-v1"\n"ppo.learning_rate" = nan\n',
    "env_unknown.toml": b'[base]\nenv = "NoSuchEnv-v0"\n',
    "bad_toml.toml": b"[grid\nalgo = ",
    "random_n0.toml": SPEC.encode() + b'[random]\nn = 0\n"ppo.learning_rate" = {uniform = [0.1, 0.2]}\n',
    "random_n_str.toml": SPEC.encode() + b'[random]\nn = "4"\n"ppo.learning_rate" = {uniform = [0.1, 0.2]}\n',
    "random_lo_hi.toml": SPEC.encode() + b'[random]\n"ppo.learning_rate" = {uniform = [0.2, 0.1]}\n',
    "random_log0.toml": SPEC.encode() + b'[random]\n"ppo.learning_rate" = {log_uniform = [0.0, 0.1]}\n',
    "random_shape.toml": SPEC.encode() + b'[random]\n"ppo.learning_rate" = {normal = [0, 1]}\n',
    "random_choice_empty.toml": SPEC.encode() + b'[random]\n"algo" = {choice = []}\n',
    "configs_scalar.toml": SPEC.encode() + b"configs = 3\n",
    "exclude_unknown.toml": b'exclude = [{algo = "ppo"}]\n' + SPEC.encode(),
}
"""Spec files written in the work folder (what a user's editor or a wrong file gives)."""

CASES: list[tuple[list[str], str]] = [
    # ---- resume
    *[(["resume", v], "refused") for v in ("", "   ", "{tmp}/nope", "{tmp}/a_file", "/etc/passwd", "/dev/null")],
    *[(["resume", "{tmp}/run", "--total-steps", v], "refused") for v in ("-1", "0", "abc", "1.5", "nan", "64")],
    (["resume", "{tmp}/run", "--total-steps", "1e3"], "valid"),
    (["resume", "{tmp}/run", "--checkpoint", "{tmp}/nope.msgpack"], "refused"),
    (["resume", "{tmp}/run", "--checkpoint", "{tmp}/garbage.msgpack"], "refused"),
    (["resume", "{tmp}/run", "--checkpoint", "{tmp}"], "refused"),
    (["resume", "{tmp}/empty_dir"], "refused"),
    (["resume", "{tmp}/run", "--import", "no_such_module_xyz"], "refused"),
    (["resume", "{tmp}/run", "--totl-steps", "5"], "refused"),
    (["resume", "{tmp}/run"], "valid"),
    # ---- eval
    *[(["eval", v], "refused") for v in ("", "   ", "{tmp}/nope", "{tmp}/a_file", "/etc/passwd", "{tmp}/empty_dir")],
    *[(["eval", "{tmp}/run", "--episodes", v], "refused") for v in BAD_INTS],
    *[(["eval", "{tmp}/run", "--num-envs", v], "refused") for v in BAD_INTS],
    *[(["eval", "{tmp}/run", "--seed", v], "refused") for v in ("-1", "abc", "1.5", "4294967296")],
    *[(["eval", "{tmp}/run", "--video-episodes", v], "refused") for v in ("0", "-1", "11")],
    (["eval", "{tmp}/run", "--video", "--num-envs", "2"], "refused"),
    (["eval", "{tmp}/run", "--import", "no_such_module_xyz"], "refused"),
    (["eval", "{tmp}/run", "--deterministic", "maybe"], "refused"),
    (["eval", "{tmp}/run", "--episodes", "1e2"], "valid"),
    (["eval", "{tmp}/run", "--episodes", "3", "--num-envs", "2"], "valid"),
    # ---- plot
    *[(["plot", v, "--out", "{tmp}/p.png"], "refused") for v in ("{tmp}/nope", "/etc/passwd", "{tmp}/empty_dir")],
    (["plot", "{tmp}/binary.toml", "--out", "{tmp}/p.png"], "refused"),
    (["plot", "{tmp}/empty.csv", "--out", "{tmp}/p.png"], "refused"),
    (["plot", "{tmp}/header_only.csv", "--out", "{tmp}/p.png"], "refused"),
    (["plot", "{tmp}/other.csv", "--out", "{tmp}/p.png"], "refused"),
    (["plot", "--out", "{tmp}/p.png"], "refused"),
    *[(["plot", "{tmp}/run", "--bins", v], "refused") for v in ("0", "-5", "abc", "1.5", "99999999999")],
    *[
        (["plot", "{tmp}/run", "--out", v], "refused")
        for v in ("", "   ", "{tmp}/cmp.xyz", "/dev/null/x.png", "{tmp}/a_file/x.png", "{tmp}/empty_dir", "{tmp}/d/")
    ],
    (["plot", "{tmp}/run", "--out", "/proc/proxrl-nope/x.png"], "refused"),
    (["plot", "{tmp}/run", "--column", "entropyy"], "refused"),
    (["plot", "{tmp}/run", "--column", ""], "refused"),
    (["plot", "{tmp}/run", "--out", "{tmp}/x"], "valid"),
    (["plot", "{tmp}/run", "--out", "{tmp}/new/p.svg", "--bins", "5"], "valid"),
    # ---- sweep
    *[(["sweep", "{tmp}/" + name], "refused") for name in SPECS],
    *[(["sweep", v], "refused") for v in ("", "{tmp}/nope.toml", "{tmp}/empty_dir", "/dev/null")],
    *[(["sweep", "{tmp}/spec.toml", "--workers", v], "refused") for v in BAD_INTS],
    *[
        (["sweep", "{tmp}/spec.toml", "--out", v], "refused")
        for v in ("", "   ", "/dev/null", "{tmp}/a_file", "{tmp}/a_file/x", "/proc/proxrl-nope/x")
    ],
    (["sweep", "{tmp}/spec.toml", "--backend", "slurm"], "refused"),
    (["sweep", "{tmp}/spec.toml", "--backend", "local", "--ray-address", "nohost:1"], "refused"),
    (["sweep", "{tmp}/spec.toml", "--import", "no_such_module_xyz"], "refused"),
    (["sweep", "{tmp}/spec.toml", "--wokers", "2"], "refused"),
    (["sweep", "{tmp}/spec.toml", "--out", "{tmp}/sweep_ok", "--workers", "1"], "valid"),
    # ---- reproduce
    *[(["reproduce", t, "--seeds", v], "refused") for t in ("discrete", "hopper") for v in ("0", "-1", "abc")],
    *[(["reproduce", "discrete", "--seeds", v], "refused") for v in ("1.5", "nan", "99999999999")],
    *[(["reproduce", "discrete", "--total-steps", v], "refused") for v in ("-1", "0", "1", "abc", "1.5", "nan")],
    *[(["reproduce", "discrete", "--workers", v], "refused") for v in ("0", "-1", "abc", "99999999")],
    *[
        (["reproduce", "discrete", "--out", v], "refused")
        for v in ("", "   ", "/dev/null", "{tmp}/a_file", "/proc/proxrl-nope/x")
    ],
    *[(["reproduce", "discrete", "--runs-dir", v], "refused") for v in ("", "/dev/null", "{tmp}/a_file/x")],
    (["reproduce", "hopper", "--methods", "ppo", "--env", "nosuch-v0"], "refused"),
    (["reproduce", "hopper", "--methods", "sac"], "refused"),
    (["reproduce", "hopper", "--methods"], "refused"),
    (["reproduce", "hopper", "--env"], "refused"),
    (["reproduce", "cartpole"], "refused"),
    (["reproduce", "discrete", "--env-kwargs", "g"], "refused"),
    (["reproduce", "discrete", "--import", "no_such_module_xyz"], "refused"),
    (["reproduce", "discrete", "--env-id", "CartPole-v1"], "refused"),
    (["reproduce", "discrete", "--seeds", "1", "--total-steps", "1e4", "--out", "{tmp}/rep_ok"], "valid"),
    # ---- summarize
    *[
        (["summarize", v], "refused")
        for v in ("", "{tmp}/nope", "{tmp}/a_file", "{tmp}/empty_dir", "{tmp}/bad_sweep", "{tmp}/wrong_sweep")
    ],
    (["summarize", "{tmp}/sweep_done"], "valid"),
    # ---- train (beyond bench/reliability.py's)
    (["train", "--run-dir", ""], "refused"),
    (["train", "--run-dir", "   "], "refused"),
    (["train", "--run-dir", "{tmp}/R", "--no-save"], "refused"),
    (["train", "--env-id", "CartPole-v1"], "refused"),
    (["train", "--total-timesteps", "1000"], "refused"),
    (["train", "--totl-steps", "1000"], "refused"),
    (["train", "--total-steps", "1234.5", "--run-dir", "{tmp}/R2"], "refused"),
    (["train", "--total-steps", "1e4", "--run-dir", "{tmp}/R1"], "valid"),
    # ---- the command itself
    (["trian"], "refused"),
    ([], "refused"),
]
"""(argv, expected) of every subcommand but train's bad values (those come from bench/reliability.py)."""

TRAIN_BASE = ["--env", "CartPole-v1", "--total-steps", "128", "--num-envs", "2", "--ppo.num-steps", "64"]
TRAIN_BASE += ["--ppo.num-minibatches", "2", "--ppo.num-epochs", "1", "--no-progress", "--no-tensorboard"]


class Reached(Exception):  # noqa: N818 - not an error: the command got to its work
    """Raised instead of the work."""


class Hang(BaseException):
    """The case ran past the timeout."""


def _reliability():
    spec = importlib.util.spec_from_file_location("bench_reliability", ROOT / "bench" / "reliability.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def prepare(work: Path) -> None:
    """The files the cases name: a finished tiny run, a finished fake sweep, specs, CSVs and others."""
    from proxrl.cli import main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = main(["train", *TRAIN_BASE, "--run-dir", str(work / "run")])
    assert code == 0, "the tiny run the cases resume and evaluate did not train"
    (work / "garbage.msgpack").write_bytes(b"garbage")
    (work / "a_file").write_text("not a run\n")
    (work / "empty_dir").mkdir()
    (work / "empty.csv").write_text("")
    (work / "header_only.csv").write_text("iteration,global_step,episodic_return\n")
    (work / "other.csv").write_text("a,b\n1,2\n")
    (work / "spec.toml").write_text(SPEC)
    for name, data in SPECS.items():
        (work / name).write_bytes(data)
    (work / "bad_sweep").mkdir()
    (work / "bad_sweep" / "sweep.json").write_text("{not json")
    (work / "wrong_sweep").mkdir()
    (work / "wrong_sweep" / "sweep.json").write_text('{"trials": 5}')
    done = work / "sweep_done"
    (done / "trials").mkdir(parents=True)
    import shutil

    from proxrl.config import from_dict

    cfg = json.loads((work / "run" / "config.json").read_text())
    shutil.copytree(work / "run", done / "trials" / "base_seed0")
    trial = {"config_id": "base", "seed": 0, "overrides": {}, "run_dir": str(done / "trials" / "base_seed0")}
    trial["config"] = cfg.get("config", cfg)
    from_dict(trial["config"])  # a config proxrl reads back
    (done / "sweep.json").write_text(json.dumps({"name": "done", "spec": {}, "trials": [trial]}))


def _patch_work() -> list[tuple[Any, str, Any]]:
    import proxrl.evaluate
    import proxrl.runsets.reproduce
    import proxrl.runsets.sweep
    import proxrl.train

    def reached(*args: Any, **kwargs: Any) -> None:
        raise Reached

    targets = [
        (proxrl.train, "train"),
        (proxrl.runsets.sweep, "run_units"),
        (proxrl.runsets.reproduce, "run_units"),
        (proxrl.evaluate, "load"),  # proxrl eval reaches its work when it loads the run (proxrl.load)
    ]
    saved = [(mod, name, getattr(mod, name)) for mod, name in targets]
    for mod, name in targets:
        setattr(mod, name, reached)
    return saved


def _on_alarm(signum: int, frame: Any) -> None:
    raise Hang


def run_case(argv: list[str], expected: str, timeout: float) -> dict[str, Any]:
    from proxrl.cli import main

    err, out = io.StringIO(), io.StringIO()
    traceback, reached, hang = None, False, False
    old = signal.signal(signal.SIGALRM, _on_alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except Reached:
            code, reached = 0, True
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
        except Hang:
            code, hang = -1, True
        except BaseException as e:  # noqa: BLE001 - a traceback is what the fuzz counts
            code, traceback = 1, f"{type(e).__name__}: {e}"
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
    text = err.getvalue() + out.getvalue()
    rec: dict[str, Any] = {"argv": " ".join(repr(a) if not a.strip() or " " in a else a for a in argv)}
    rec |= {"expected": expected, "exit": code, "reached_work": reached}
    rec["traceback"] = traceback or ("Traceback" in text)
    rec["message"] = _reliability_message(text)
    rec["hang"] = hang or (expected == "refused" and reached)
    rec["silent_acceptance"] = expected == "refused" and code == 0 and not reached and not hang
    if expected == "valid":
        rec["outcome"] = "valid" if (reached or code == 0) and not rec["traceback"] else "valid case failed"
    elif rec["traceback"]:
        rec["outcome"] = "traceback"
    elif rec["hang"]:
        rec["outcome"] = "hang"
    elif rec["silent_acceptance"]:
        rec["outcome"] = "silent acceptance"
    else:
        rec["outcome"] = "refused" if rec["message"] else "refused without a message"
    return rec


_MESSAGE = None


def _reliability_message(text: str) -> str:
    global _MESSAGE
    if _MESSAGE is None:
        _MESSAGE = _reliability()._message
    return _MESSAGE(text)


def all_cases(work: Path, train_cases: bool = True) -> list[tuple[list[str], str]]:
    """Every case with its paths in ``work``: bench/reliability.py's train/resume/eval/sweep cases, then this
    file's, without repeats."""
    cases: list[tuple[list[str], str]] = []
    if train_cases:
        for argv in _reliability().FUZZ:
            argv = [a.replace("{tmp}", str(work)) for a in argv]
            if argv[0] == "train":
                argv = [argv[0], *TRAIN_BASE, *argv[1:], "--run-dir", str(work / f"fuzz{len(cases)}")]
            cases.append((argv, "refused"))
    for argv, expected in CASES:
        argv = [a.replace("{tmp}", str(work)) for a in argv]
        if argv[:1] == ["train"]:
            argv = [argv[0], *TRAIN_BASE[2:], "--env", "CartPole-v1", *argv[1:]]
        cases.append((argv, expected))
    seen: set[tuple[str, ...]] = set()
    unique = []
    for argv, expected in cases:
        if tuple(argv) not in seen:
            seen.add(tuple(argv))
            unique.append((argv, expected))
    return unique


def fuzz(work: Path, timeout: float = 60.0, train_cases: bool = True) -> list[dict[str, Any]]:
    """Run every case in ``work`` (``train_cases=False``: without bench/reliability.py's); one record each."""
    prepare(work)
    saved = _patch_work()
    try:
        out = []
        for argv, expected in all_cases(work, train_cases):
            rec = run_case(argv, expected, timeout)
            rec["subcommand"] = (argv[:1] or ["(none)"])[0]
            out.append(rec)
        return out
    finally:
        for mod, name, value in saved:
            setattr(mod, name, value)


def summarize(records: list[dict[str, Any]]) -> str:
    count = lambda what: sum(r["outcome"] == what for r in records)  # noqa: E731
    subs = sorted({r["subcommand"] for r in records})
    per = ", ".join(f"{s} {sum(r['subcommand'] == s for r in records)}" for s in subs)
    lines = [
        f"command fuzz: {len(records)} distinct invocations ({per}); {count('refused')} refused with one message, "
        f"{count('valid')} valid runs, {count('traceback')} tracebacks, {count('hang')} hangs, "
        f"{count('silent acceptance')} silent acceptances, {count('refused without a message')} refused without "
        f"a message, {count('valid case failed')} valid cases that failed"
    ]
    lines += [
        f"  {r['outcome'].upper()}: {r['argv']}: {r['traceback'] or r['message']}"
        for r in records
        if r["outcome"] not in ("refused", "valid")
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds before a case counts as a hang")
    ap.add_argument("--out", default=None, help="JSON file of every case")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="proxrl-command-fuzz-") as tmp:
        records = fuzz(Path(tmp), args.timeout)
    print(summarize(records))
    if args.out:
        Path(args.out).write_text(json.dumps(records, indent=1) + "\n")
    return records


if __name__ == "__main__":
    main()
