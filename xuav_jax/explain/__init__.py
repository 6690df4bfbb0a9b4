"""Explanations: moving-window attributions, action classes, text and visuals (paper IV).

``python -m xuav_jax.explain --episode 2 --window 91 [--method ...]`` is the command; the
pieces are :mod:`attribution` (the methods, their registry and references, window mean),
:mod:`classes` (Fig. 2, and the held classes of steady windows), :mod:`text` (IV-A),
:mod:`visual` (IV-B), :mod:`sources` (the recording and policy an explanation reads, flown when
missing) and :mod:`trust` (the trust suite's metrics).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from xuav_jax.explain.classes import HELD, NONE, ClassConfig, is_paper_window, paper_classes, window_classes
from xuav_jax.explain.text import explanation_line, held_line
from xuav_jax.sim import features

DEFAULT_WINDOW = 5  # steps: 0.5 s at 10 Hz (paper IV)


@dataclasses.dataclass
class WindowExplanation:
    """Everything said about one window of one episode."""

    start: int
    size: int
    gradients: np.ndarray  # (2, F) window-mean attribution (the paper's gradient by default)
    values: np.ndarray  # (F,) features at the window's first step
    classes: dict  # action name -> class (the paper's, or Held / - in a steady window)
    chosen: dict  # action name -> chosen feature indices
    lines: list  # the textual explanation, one line per action
    layout: features.FeatureLayout = features.DEFAULT_LAYOUT  # the depth grid: names the features

    @property
    def distinguishable(self) -> bool:
        """Whether the paper explains the window: some action has a Fig. 2 class."""
        return is_paper_window(self.classes)

    @property
    def steady(self) -> bool:
        """Whether the window is steady: no Fig. 2 class, and some action held."""
        return not self.distinguishable and HELD in self.classes.values()

    def to_json(self) -> dict:
        names = self.layout.names
        return {
            "window": [self.start, self.start + self.size - 1],
            "classes": self.classes,
            "paper_window": self.distinguishable,
            "text": self.lines,
            "chosen": {k: [names[i] for i in v] for k, v in self.chosen.items()},
            "feature_values": dict(zip(names, map(float, self.values))),
            "attributions": {name: dict(zip(names, map(float, row)))
                             for name, row in zip(features.ACTION_NAMES, self.gradients)},
        }


action_classes = paper_classes
"""Fig. 2 class of each action over a window (:func:`xuav_jax.explain.classes.paper_classes`)."""


def distinguishable_windows(actions: np.ndarray, size: int = DEFAULT_WINDOW, step: int = 1,
                            cfg: ClassConfig = ClassConfig()) -> list[int]:
    """First steps ``W`` (every ``step``-th) of the windows of ``actions`` (T, 2) the paper
    explains (some action with a Fig. 2 class)."""
    return [w for w in range(0, len(actions) - size + 1, step)
            if is_paper_window(paper_classes(actions[w:w + size], cfg))]


def steady_windows(actions: np.ndarray, size: int = DEFAULT_WINDOW, step: int = 1,
                   cfg: ClassConfig = ClassConfig()) -> list[int]:
    """First steps ``W`` (every ``step``-th) of the steady windows of ``actions`` (T, 2): no
    Fig. 2 class, some action held (:func:`xuav_jax.explain.classes.window_classes`)."""
    return [w for w in range(0, len(actions) - size + 1, step)
            if HELD in window_classes(actions[w:w + size], cfg).values()]


def nearest_windows(starts: list[int], w: int) -> list[int]:
    """The nearest of ``starts`` before and after ``w`` (none, one or two, in order)."""
    before = [s for s in starts if s < w]
    after = [s for s in starts if s > w]
    return ([before[-1]] if before else []) + ([after[0]] if after else [])


def explain_window(attribute: Callable, obs: np.ndarray, actions: np.ndarray, start: int, size: int = DEFAULT_WINDOW,
                   cfg: ClassConfig = ClassConfig(), layout: features.FeatureLayout = features.DEFAULT_LAYOUT,
                   contributions: bool = False) -> WindowExplanation:
    """Explain steps ``start .. start + size - 1`` of one episode.

    ``obs`` (T, F) and ``actions`` (T, 2) are the episode's recording, of the depth grid
    ``layout`` (the env's, ``env.layout``; ``ValueError`` if ``F`` is not its feature count);
    ``attribute`` maps the window's observations (size, F) to its attribution (2, F), e.g.
    :func:`xuav_jax.explain.attribution.make_attribution`.  A window the paper explains gets
    its classes and lines; a steady one gets :data:`HELD` classes, whose lines name the features
    that hold each held action (:func:`xuav_jax.explain.text.held_line`) when ``contributions``
    says the attribution is a signed contribution against a reference (every method but the
    gradient), and no features otherwise.
    """
    if np.shape(obs)[-1] != layout.num_features:
        raise ValueError(f"observations of {np.shape(obs)[-1]} features do not fit the {layout} depth grid "
                         f"({layout.num_features} features)")
    sl = slice(start, start + size)
    grads = np.asarray(attribute(obs[sl]))
    values = np.asarray(obs[start])
    classes = window_classes(actions[sl], cfg)
    lines, chosen = [], {}
    for row, name in zip(grads, features.ACTION_NAMES):
        if classes[name] == HELD:
            line, idx = held_line(name, row, values, layout, contributions)
        else:
            line, idx = explanation_line(name, classes[name], row, values, layout)
        lines.append(line)
        chosen[name] = idx
    return WindowExplanation(start, size, grads, values, classes, chosen, lines, layout)
