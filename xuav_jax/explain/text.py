"""Textual explanation (paper IV-A): the top-3 features behind each distinguishable action.

When the velocity increases or the yaw rate is positive (right) only features with positive
window-mean attributions count; when it decreases or turns left only negative ones; the three
largest in size are chosen.  A chosen depth feature reads ``Obstacle at Grid (r,c)`` or
``Vacant at Grid (r,c)``; a run of depth features of the same kind shares the words, as in
the paper: ``Relative Yaw, Obstacle at Grid (2,3) and Grid (3,3)``.

Obstacle or vacant is read from the cell's value at the window's first step (the step whose
depth image the visual explanation shows): an obstacle when the value is at least
:func:`obstacle_min_value` (nearer than 19 m at the 20 m range), vacant otherwise.  The paper says "value > 0";
the margin of 1 m (0.05 in feature units) is about the ZED 2's depth error near its 20 m
range (under 5 % of the depth), so depth noise smaller than the sensor's resolution cannot
turn a vacant cell (value exactly 0) into an obstacle.  An obstacle beyond 19 m reads vacant.
"""

from __future__ import annotations

import numpy as np

from xuav_jax.explain.classes import NONE, sign_of
from xuav_jax.sim import features

TOP_K = 3
OBSTACLE_MIN_DEPTH_MARGIN = 1.0  # m below the 20 m range: about the depth camera's error there
OBSTACLE_MIN_VALUE = OBSTACLE_MIN_DEPTH_MARGIN / features.DEPTH_RANGE  # 0.05 in feature units (20 m range)


def obstacle_min_value(layout: features.FeatureLayout = features.DEFAULT_LAYOUT) -> float:
    """The margin in ``layout``'s feature units (its camera's range): 0.05 at 20 m."""
    return OBSTACLE_MIN_DEPTH_MARGIN / layout.depth_range


def is_obstacle(value, layout: features.FeatureLayout = features.DEFAULT_LAYOUT) -> np.ndarray:
    """Whether depth feature value(s) of ``layout`` mark an obstacle: ``value >= obstacle_min_value(layout)``."""
    return np.asarray(value) >= obstacle_min_value(layout)


def ranking(attribution: np.ndarray, sign: int) -> np.ndarray:
    """All F feature indices, most supportive of the ``sign`` direction first (F,).

    Ordered by ``sign * attribution``, descending (stable), so the paper's top-k are its
    first ``k`` whenever ``k`` features have the sign.
    """
    return np.argsort(-np.asarray(attribution, np.float64) * sign, kind="stable")


def top_features(gradients: np.ndarray, sign: int, k: int = TOP_K) -> list[int]:
    """Indices of the ``k`` largest attributions of the given sign (fewer if fewer have it)."""
    g = np.asarray(gradients, np.float64) * sign
    order = [int(i) for i in np.argsort(-g, kind="stable") if g[i] > 0]
    return order[:k]


def _phrase(index: int, value: float, previous_kind: str | None, layout: features.FeatureLayout) -> tuple[str, str | None]:
    if not layout.is_depth(index):
        return layout.names[index], None
    r, c = layout.depth_cell(index)
    kind = "Obstacle" if is_obstacle(value, layout) else "Vacant"
    grid = f"Grid ({r},{c})"
    return (grid if kind == previous_kind else f"{kind} at {grid}"), kind


def _check(values: np.ndarray, layout: features.FeatureLayout) -> None:
    if np.shape(values)[-1:] != (layout.num_features,):
        raise ValueError(f"{np.shape(values)[-1:]} feature values do not fit the {layout} grid's {layout.num_features}")


def describe(indices: list[int], values: np.ndarray, layout: features.FeatureLayout = features.DEFAULT_LAYOUT) -> str:
    """``A, B and C`` for the chosen features, in the paper's words (``values`` (F,) of ``layout``)."""
    _check(values, layout)
    parts, kind = [], None
    for i in indices:
        text, kind = _phrase(i, float(values[i]), kind, layout)
        parts.append(text)
    if len(parts) <= 1:
        return "".join(parts)
    return ", ".join(parts[:-1]) + " and " + parts[-1]


def explanation_line(action_name: str, action_class: str, gradients: np.ndarray, values: np.ndarray,
                     layout: features.FeatureLayout = features.DEFAULT_LAYOUT) -> tuple[str, list[int]]:
    """The paper's line, e.g. ``Velocity Action : Gradual Decrease Due to : Relative Yaw, ...``.

    ``gradients`` (F,) is the window's attribution of this action (any method), ``values``
    (F,) the features at the window's first step, both of ``layout`` (the env's depth grid).
    Returns the line and the chosen feature indices (empty for ``-``).
    """
    if action_class == NONE:
        return f"{action_name} Action : -", []
    chosen = top_features(gradients, sign_of(action_class))
    if not chosen:
        return f"{action_name} Action : {action_class}", []
    return f"{action_name} Action : {action_class} Due to : {describe(chosen, values, layout)}", chosen


def held_sign(attribution: np.ndarray) -> int:
    """The direction a held action is held in, away from the reference: the sign of its summed
    contributions (F,) (+1 when they sum to zero or more)."""
    return 1 if float(np.sum(np.asarray(attribution, np.float64))) >= 0 else -1


def held_line(action_name: str, attribution: np.ndarray, values: np.ndarray,
              layout: features.FeatureLayout = features.DEFAULT_LAYOUT, contributions: bool = True) -> tuple[str, list[int]]:
    """The line of a held action (:data:`xuav_jax.explain.classes.HELD`), in the paper's form:
    ``Velocity Action : Held Due to : Vacant at Grid (3,3), Grid (2,3) and Relative Yaw``.

    ``attribution`` (F,) is the window's signed contribution of each feature against the
    method's reference; the features that hold the action where it is are the top 3 that push
    it the way all of them together do (:func:`held_sign`), away from where the reference would
    put it.  Without ``contributions`` (the gradient: a slope, not a contribution) no feature is
    named.  Returns the line and the chosen feature indices.
    """
    if not contributions:
        return f"{action_name} Action : Held", []
    chosen = top_features(attribution, held_sign(attribution))
    if not chosen:
        return f"{action_name} Action : Held", []
    return f"{action_name} Action : Held Due to : {describe(chosen, values, layout)}", chosen
