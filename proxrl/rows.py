"""One metrics row per iteration, and the check of the update's loss, shared by every training loop
(the host loop of :mod:`proxrl.train` and the on-device loop of :mod:`proxrl.ondevice`)."""

from __future__ import annotations

import math

from proxrl.errors import ProxrlError

__all__ = ["ModelError", "check_update", "iteration_row"]


class ModelError(ProxrlError, FloatingPointError):
    """The model produced a non-finite action, loss or gradient."""


def check_update(m: dict[str, float], iteration: int, nonfinite: str, where: str = "", hint: str = "") -> None:
    """With ``nonfinite='stop'``, raise :class:`ModelError` when the iteration's update had a non-finite
    loss or gradient (``losses/nonfinite`` > 0 or ``losses/total`` not finite)."""
    if nonfinite == "stop" and (m["losses/nonfinite"] > 0 or not math.isfinite(m["losses/total"])):
        raise ModelError(
            f"the model produced a non-finite loss or gradient at iteration {iteration}{where} "
            f"(loss {m['losses/total']}){hint}"
        )


def iteration_row(
    iteration: int,
    update_metrics: dict[str, float],
    episode_return: float,
    episode_length: float,
    episodes: int | float,
    global_step: int,
    elapsed: float,
) -> dict[str, float]:
    """The row of iteration ``iteration`` (1-based): the episodes that ended in its rollout (mean return
    and length, NaN when none did), the update's metrics, steps per second and wall time so far."""
    return {
        "iteration": iteration,
        "charts/episodic_return": episode_return,
        "charts/episodic_length": episode_length,
        "charts/episodes": episodes,
        **update_metrics,
        "charts/sps": global_step / elapsed,
        "charts/time": elapsed,
    }
