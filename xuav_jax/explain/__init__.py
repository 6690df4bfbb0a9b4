"""Explanations: moving-window gradients, action classes, text and visuals (paper IV).

``python -m xuav_jax.explain --episode 2 --window 91`` is the command; the pieces are
:mod:`attribution` (jax.jacobian over the policy, window mean), :mod:`classes` (Fig. 2),
:mod:`text` (IV-A) and :mod:`visual` (IV-B).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from xuav_jax import features
from xuav_jax.explain.classes import (
    ClassConfig,
    classify_velocity,
    classify_yaw,
    velocity_command,
    yaw_rate_command_deg,
)
from xuav_jax.explain.text import explanation_line

DEFAULT_WINDOW = 5  # steps: 0.5 s at 10 Hz (paper IV)


@dataclasses.dataclass
class WindowExplanation:
    """Everything said about one window of one episode."""

    start: int
    size: int
    gradients: np.ndarray  # (2, 29) window-mean d action / d feature
    values: np.ndarray  # (29,) features at the window's first step
    classes: dict  # action name -> class
    chosen: dict  # action name -> chosen feature indices
    lines: list  # the textual explanation, one line per action

    def to_json(self) -> dict:
        return {
            "window": [self.start, self.start + self.size - 1],
            "classes": self.classes,
            "text": self.lines,
            "chosen": {k: [features.FEATURE_NAMES[i] for i in v] for k, v in self.chosen.items()},
            "feature_values": dict(zip(features.FEATURE_NAMES, map(float, self.values))),
            "gradients": {name: dict(zip(features.FEATURE_NAMES, map(float, row)))
                          for name, row in zip(features.ACTION_NAMES, self.gradients)},
        }


def explain_window(window_gradients, obs: np.ndarray, actions: np.ndarray, start: int, size: int = DEFAULT_WINDOW,
                   cfg: ClassConfig = ClassConfig()) -> WindowExplanation:
    """Explain steps ``start .. start + size - 1`` of one episode.

    ``obs`` (T, 29) and ``actions`` (T, 2) are the episode's recording; ``window_gradients``
    comes from :func:`xuav_jax.explain.attribution.make_window_gradients`.
    """
    sl = slice(start, start + size)
    grads = np.asarray(window_gradients(obs[sl]))
    values = np.asarray(obs[start])
    classes = {
        "Velocity": classify_velocity(velocity_command(actions[sl, 0]), cfg),
        "Yaw Rate": classify_yaw(yaw_rate_command_deg(actions[sl, 1]), cfg),
    }
    lines, chosen = [], {}
    for row, name in zip(grads, features.ACTION_NAMES):
        line, idx = explanation_line(name, classes[name], row, values)
        lines.append(line)
        chosen[name] = idx
    return WindowExplanation(start, size, grads, values, classes, chosen, lines)
