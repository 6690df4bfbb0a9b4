"""Explanations: moving-window attributions, action classes, text and visuals (paper IV).

``python -m xuav_jax.explain --episode 2 --window 91 [--method ...]`` is the command; the
pieces are :mod:`attribution` (the methods, their registry and references, window mean),
:mod:`classes` (Fig. 2), :mod:`text` (IV-A) and :mod:`visual` (IV-B).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from xuav_jax.explain.classes import (
    NONE,
    ClassConfig,
    classify_velocity,
    classify_yaw,
    velocity_command,
    yaw_rate_command_deg,
)
from xuav_jax.explain.text import explanation_line
from xuav_jax.sim import features

DEFAULT_WINDOW = 5  # steps: 0.5 s at 10 Hz (paper IV)


@dataclasses.dataclass
class WindowExplanation:
    """Everything said about one window of one episode."""

    start: int
    size: int
    gradients: np.ndarray  # (2, F) window-mean attribution (the paper's gradient by default)
    values: np.ndarray  # (F,) features at the window's first step
    classes: dict  # action name -> class
    chosen: dict  # action name -> chosen feature indices
    lines: list  # the textual explanation, one line per action
    layout: features.FeatureLayout = features.DEFAULT_LAYOUT  # the depth grid: names the features

    @property
    def distinguishable(self) -> bool:
        """Whether any action of the window has a class other than ``-``."""
        return any(c != NONE for c in self.classes.values())

    def to_json(self) -> dict:
        names = self.layout.names
        return {
            "window": [self.start, self.start + self.size - 1],
            "classes": self.classes,
            "text": self.lines,
            "chosen": {k: [names[i] for i in v] for k, v in self.chosen.items()},
            "feature_values": dict(zip(names, map(float, self.values))),
            "attributions": {name: dict(zip(names, map(float, row)))
                             for name, row in zip(features.ACTION_NAMES, self.gradients)},
        }


def action_classes(actions: np.ndarray, cfg: ClassConfig = ClassConfig()) -> dict:
    """Fig. 2 class of each action over a window: ``actions`` (window, 2) -> {name: class}."""
    actions = np.asarray(actions)
    return {
        features.ACTION_NAMES[0]: classify_velocity(velocity_command(actions[:, 0]), cfg),
        features.ACTION_NAMES[1]: classify_yaw(yaw_rate_command_deg(actions[:, 1]), cfg),
    }


def distinguishable_windows(actions: np.ndarray, size: int = DEFAULT_WINDOW, step: int = 1,
                            cfg: ClassConfig = ClassConfig()) -> list[int]:
    """First steps ``W`` (every ``step``-th) of the windows of ``actions`` (T, 2) with a
    distinguishable action."""
    return [w for w in range(0, len(actions) - size + 1, step)
            if any(c != NONE for c in action_classes(actions[w:w + size], cfg).values())]


def nearest_windows(starts: list[int], w: int) -> list[int]:
    """The nearest of ``starts`` before and after ``w`` (none, one or two, in order)."""
    before = [s for s in starts if s < w]
    after = [s for s in starts if s > w]
    return ([before[-1]] if before else []) + ([after[0]] if after else [])


def explain_window(attribute: Callable, obs: np.ndarray, actions: np.ndarray, start: int, size: int = DEFAULT_WINDOW,
                   cfg: ClassConfig = ClassConfig(), layout: features.FeatureLayout = features.DEFAULT_LAYOUT
                   ) -> WindowExplanation:
    """Explain steps ``start .. start + size - 1`` of one episode.

    ``obs`` (T, F) and ``actions`` (T, 2) are the episode's recording, of the depth grid
    ``layout`` (the env's, ``env.layout``; ``ValueError`` if ``F`` is not its feature count);
    ``attribute`` maps the window's observations (size, F) to its attribution (2, F), e.g.
    :func:`xuav_jax.explain.attribution.make_attribution`.
    """
    if np.shape(obs)[-1] != layout.num_features:
        raise ValueError(f"observations of {np.shape(obs)[-1]} features do not fit the {layout} depth grid "
                         f"({layout.num_features} features)")
    sl = slice(start, start + size)
    grads = np.asarray(attribute(obs[sl]))
    values = np.asarray(obs[start])
    classes = action_classes(actions[sl], cfg)
    lines, chosen = [], {}
    for row, name in zip(grads, features.ACTION_NAMES):
        line, idx = explanation_line(name, classes[name], row, values, layout)
        lines.append(line)
        chosen[name] = idx
    return WindowExplanation(start, size, grads, values, classes, chosen, lines, layout)
