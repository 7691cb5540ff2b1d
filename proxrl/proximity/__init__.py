"""The proximity framework of the paper: statistics f, distances d, anchors theta~, magnitudes k."""

from proxrl.proximity import anchors, distances, magnitudes, statistics
from proxrl.proximity.constraint import (
    Constraint,
    ConstraintState,
    advance_anchors,
    advance_magnitudes,
    build_constraints,
    init_constraint_states,
    proximity_penalty,
)
from proxrl.proximity.statistics import register as register_statistic

__all__ = [
    "Constraint",
    "ConstraintState",
    "advance_anchors",
    "advance_magnitudes",
    "anchors",
    "build_constraints",
    "distances",
    "init_constraint_states",
    "magnitudes",
    "proximity_penalty",
    "register_statistic",
    "statistics",
]
