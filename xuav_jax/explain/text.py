"""Textual explanation (paper IV-A): the top-3 features behind each distinguishable action.

When the velocity increases or the yaw rate is positive (right) only features with positive
window-mean gradients count; when it decreases or turns left only negative ones; the three
largest in size are chosen.  A depth feature with value > 0 reads ``Obstacle at Grid (r,c)``,
with value 0 ``Vacant at Grid (r,c)``; a run of depth features of the same kind shares the
words, as in the paper: ``Relative Yaw, Obstacle at Grid (2,3) and Grid (3,3)``.
"""

from __future__ import annotations

import numpy as np

from xuav_jax import features
from xuav_jax.explain.classes import NONE, sign_of

TOP_K = 3


def top_features(gradients: np.ndarray, sign: int, k: int = TOP_K) -> list[int]:
    """Indices of the ``k`` largest gradients of the given sign (fewer if fewer have it)."""
    g = np.asarray(gradients, np.float64) * sign
    order = [int(i) for i in np.argsort(-g, kind="stable") if g[i] > 0]
    return order[:k]


def _phrase(index: int, value: float, previous_kind: str | None) -> tuple[str, str | None]:
    if index >= features.NUM_DEPTH:
        return features.FEATURE_NAMES[index], None
    r, c = features.depth_cell(index)
    kind = "Obstacle" if value > 0 else "Vacant"
    grid = f"Grid ({r},{c})"
    return (grid if kind == previous_kind else f"{kind} at {grid}"), kind


def describe(indices: list[int], values: np.ndarray) -> str:
    """``A, B and C`` for the chosen features, in the paper's words."""
    parts, kind = [], None
    for i in indices:
        text, kind = _phrase(i, float(values[i]), kind)
        parts.append(text)
    if len(parts) <= 1:
        return "".join(parts)
    return ", ".join(parts[:-1]) + " and " + parts[-1]


def explanation_line(action_name: str, action_class: str, gradients: np.ndarray, values: np.ndarray) -> tuple[str, list[int]]:
    """The paper's line, e.g. ``Velocity Action : Gradual Decrease Due to : Relative Yaw, ...``.

    Returns the line and the chosen feature indices (empty for ``-``).
    """
    if action_class == NONE:
        return f"{action_name} Action : -", []
    chosen = top_features(gradients, sign_of(action_class))
    if not chosen:
        return f"{action_name} Action : {action_class}", []
    return f"{action_name} Action : {action_class} Due to : {describe(chosen, values)}", chosen
