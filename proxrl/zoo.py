"""``python -m proxrl.zoo train|enjoy ...``: the RL Baselines3 Zoo (``rl_zoo3``) with PC-PPO as ``--algo pcppo``.

:func:`register` adds :class:`proxrl.sb3.PCPPO` to the zoo's table of algorithms (``rl_zoo3.utils.ALGOS``, the
one dict that the zoo's ``train``, ``enjoy``, ``record_video`` and its experiment manager all read), and
:func:`main` runs the zoo's own ``train`` or ``enjoy`` with the rest of the command line, exactly as
``python -m rl_zoo3.train`` / ``rl_zoo3.enjoy`` take it::

    python -m proxrl.zoo train --algo pcppo --env CartPole-v1 -n 20000 -f logs
    python -m proxrl.zoo enjoy --algo pcppo --env CartPole-v1 -f logs -n 1000 --no-render

Without ``--conf-file``, ``train --algo pcppo`` takes the zoo's tuned PPO hyperparameters of the env (its own
``hyperparams/ppo.yml``): PC-PPO is PPO with the proximity term, whose settings are PCPPO's defaults (the
paper's entropy constraint: squared distance, EMA anchor with decay 0.99, k = 0.01). A conf file of your own
sets them per env with PCPPO's keyword arguments (``proximity``, ``proximity_update``, ``proximity_exact``)
beside PPO's. Needs ``pip install "proxrl[zoo]"`` (rl-zoo3 2.9.2 and PyTorch; see docs/pytorch.md).

Run the zoo in a process of its own, as ``python -m proxrl.zoo`` does: importing ``rl_zoo3`` replaces
Gymnasium's ``TimeLimit`` for the whole process (``rl_zoo3.gym_patches``), which changes when episodes are
truncated, so proxrl's own trainer must not share a process with it.
"""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["ALGO", "register", "main"]

ALGO = "pcppo"
"""The name of PC-PPO in the zoo (``--algo pcppo``; logs in ``FOLDER/pcppo/ENV_N``)."""

USAGE = (
    "usage: python -m proxrl.zoo train|enjoy [the zoo's arguments, e.g. --algo pcppo --env CartPole-v1]; "
    "python -m proxrl.zoo train --help lists them"
)


class ZooUnavailable(ImportError):
    """rl_zoo3 is not installed."""


def _zoo():
    try:
        import rl_zoo3.utils
    except ImportError as e:
        raise ZooUnavailable(
            f"proxrl.zoo needs the RL Baselines3 Zoo: pip install 'proxrl[zoo]' (rl-zoo3 2.9.2) ({e})"
        ) from None
    return rl_zoo3


def register() -> None:
    """Add ``pcppo`` (:class:`proxrl.sb3.PCPPO`) to the zoo's algorithms; idempotent."""
    zoo = _zoo()
    from proxrl.sb3 import PCPPO

    zoo.utils.ALGOS[ALGO] = PCPPO


def _value(argv: list[str], *flags: str) -> str | None:
    """The value of the last of ``flags`` in ``argv`` (``--flag value`` or ``--flag=value``), else None."""
    found = None
    for i, arg in enumerate(argv):
        name, eq, value = arg.partition("=")
        if name in flags:
            found = value if eq else (argv[i + 1] if i + 1 < len(argv) else None)
    return found


def zoo_argv(script: str, argv: list[str]) -> list[str]:
    """The arguments given to the zoo's ``script``: ``argv`` with, for ``train --algo pcppo`` without a conf
    file, ``--conf-file`` of the zoo's PPO hyperparameters."""
    argv = list(argv)
    has_conf = _value(argv, "--conf-file", "-conf", "--conf") is not None
    if script == "train" and _value(argv, "--algo") == ALGO and not has_conf:
        import rl_zoo3

        argv += ["--conf-file", str(Path(rl_zoo3.__file__).parent / "hyperparams" / "ppo.yml")]
    return argv


def main(argv: list[str] | None = None) -> int:
    """Run the zoo's ``train`` or ``enjoy`` (the first argument) with ``pcppo`` registered; the exit status."""
    args = sys.argv[1:] if argv is None else list(argv)
    if not args or args[0] not in ("train", "enjoy"):
        print(f"proxrl: error: {USAGE}", file=sys.stderr)
        return 2
    script, rest = args[0], args[1:]
    try:
        register()
    except ZooUnavailable as e:
        print(f"proxrl: error: {e}", file=sys.stderr)
        return 2
    if script == "train":
        from rl_zoo3.train import train as run
    else:
        from rl_zoo3.enjoy import enjoy as run
    saved = sys.argv
    sys.argv = [f"python -m proxrl.zoo {script}", *zoo_argv(script, rest)]  # the zoo's scripts parse sys.argv
    try:
        run()
    except SystemExit as e:  # argparse's --help and usage errors
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv = saved
    return 0


if __name__ == "__main__":
    sys.exit(main())
