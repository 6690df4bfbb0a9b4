"""Action classes over a window (paper IV-A, Fig. 2).

Velocity: increase (decrease) only if the velocity command rises (falls) at every step of the
window relative to its first step; then *rapid* or *gradual* from the change between the
window's first and last step.  Yaw rate: a turn only if the yaw-rate command keeps one sign
and at least ``yaw_min_deg_s`` in size at every step; then *rapid* or *gradual* from its mean
size.  Anything else is ``-`` (no distinguishable change).

Beyond the paper, which explains only windows with a class, a window whose actions are all
``-`` is *steady* where the command is held, read with the same thresholds: the velocity is
held (:data:`HELD`) when its command ends the window within ``velocity_min_change`` (0.2 m/s) of
where it began (the paper's own "no distinguishable change"), the heading is held when the mean
yaw-rate command is smaller than ``yaw_min_deg_s`` (5 deg/s) in size (the heading changes less
over the window than in the slowest turn, whose every step is at least that; the mean is what
the paper's rapid / gradual split reads).  A held action is always ``-`` to the paper; an
action that is neither (a speed that changes back and forth, a yaw rate that wavers around a
turn) stays ``-``.  :func:`window_classes` gives a
window's classes: the paper's when it has one, else the held ones.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from xuav_jax.sim import features

NONE = "-"
HELD = "Held"
VELOCITY_CLASSES = ("Rapid Increase", "Gradual Increase", NONE, "Gradual Decrease", "Rapid Decrease")
YAW_CLASSES = ("Rapid Turn to Left", "Gradual Turn to Left", NONE, "Gradual Turn to Right", "Rapid Turn to Right")


@dataclasses.dataclass(frozen=True)
class ClassConfig:
    """Thresholds of the action classes."""

    velocity_min_change: float = 0.2
    """m/s: a first-to-last change below this is no distinguishable change"""
    velocity_rapid_change: float = 1.5
    """m/s over the window (0.5 s: 3 m/s^2) at or above which a change is rapid"""
    yaw_min_deg_s: float = 5.0
    """deg/s: a yaw-rate command smaller than this at any step is no turn"""
    yaw_rapid_deg_s: float = 40.0
    """deg/s: a mean yaw-rate command at or above this is a rapid turn"""


def velocity_command(action: np.ndarray) -> np.ndarray:
    """Velocity action in [-1, 1] -> command in m/s (see :mod:`xuav_jax.sim.env`)."""
    return (np.asarray(action) + 1.0) * 0.5 * features.V_MAX


def yaw_rate_command_deg(action: np.ndarray) -> np.ndarray:
    """Yaw-rate action in [-1, 1] -> command in deg/s, positive = right."""
    return np.degrees(np.asarray(action) * features.OMEGA_MAX)


def classify_velocity(v: np.ndarray, cfg: ClassConfig = ClassConfig()) -> str:
    """Class of a window of velocity commands ``v`` (window,) in m/s."""
    v = np.asarray(v, np.float64)
    rel = v[1:] - v[0]
    change = v[-1] - v[0]
    if abs(change) < cfg.velocity_min_change:
        return NONE
    if np.all(rel > 0):
        return "Rapid Increase" if change >= cfg.velocity_rapid_change else "Gradual Increase"
    if np.all(rel < 0):
        return "Rapid Decrease" if -change >= cfg.velocity_rapid_change else "Gradual Decrease"
    return NONE


def classify_yaw(w_deg: np.ndarray, cfg: ClassConfig = ClassConfig()) -> str:
    """Class of a window of yaw-rate commands ``w_deg`` (window,) in deg/s (positive = right)."""
    w = np.asarray(w_deg, np.float64)
    if np.all(w >= cfg.yaw_min_deg_s):
        return "Rapid Turn to Right" if w.mean() >= cfg.yaw_rapid_deg_s else "Gradual Turn to Right"
    if np.all(w <= -cfg.yaw_min_deg_s):
        return "Rapid Turn to Left" if -w.mean() >= cfg.yaw_rapid_deg_s else "Gradual Turn to Left"
    return NONE


def velocity_held(v: np.ndarray, cfg: ClassConfig = ClassConfig()) -> bool:
    """Whether velocity commands ``v`` (window,) in m/s end within ``velocity_min_change`` of the first."""
    v = np.asarray(v, np.float64)
    return bool(abs(v[-1] - v[0]) < cfg.velocity_min_change)


def heading_held(w_deg: np.ndarray, cfg: ClassConfig = ClassConfig()) -> bool:
    """Whether the mean of yaw-rate commands ``w_deg`` (window,) in deg/s is below ``yaw_min_deg_s`` in size."""
    return bool(abs(np.mean(np.asarray(w_deg, np.float64))) < cfg.yaw_min_deg_s)


def paper_classes(actions: np.ndarray, cfg: ClassConfig = ClassConfig()) -> dict:
    """Fig. 2 class of each action over a window: ``actions`` (window, 2) in [-1, 1] -> {name: class}."""
    actions = np.asarray(actions)
    return {
        features.ACTION_NAMES[0]: classify_velocity(velocity_command(actions[:, 0]), cfg),
        features.ACTION_NAMES[1]: classify_yaw(yaw_rate_command_deg(actions[:, 1]), cfg),
    }


def is_paper_window(classes: dict) -> bool:
    """Whether the paper explains a window of these classes: some action has a Fig. 2 class."""
    return any(c not in (NONE, HELD) for c in classes.values())


def window_classes(actions: np.ndarray, cfg: ClassConfig = ClassConfig()) -> dict:
    """The classes of a window ``actions`` (window, 2): the paper's (:func:`paper_classes`) when
    some action has one, else :data:`HELD` for each held action and ``-`` for the others."""
    classes = paper_classes(actions, cfg)
    if is_paper_window(classes):
        return classes
    actions = np.asarray(actions)
    held = (velocity_held(velocity_command(actions[:, 0]), cfg), heading_held(yaw_rate_command_deg(actions[:, 1]), cfg))
    return {name: HELD if h else NONE for name, h in zip(features.ACTION_NAMES, held)}


def sign_of(action_class: str) -> int:
    """+1 for an increase / right turn, -1 for a decrease / left turn, 0 for ``-`` and :data:`HELD`
    (a held action's direction is read from its attribution: :func:`xuav_jax.explain.text.held_sign`)."""
    if action_class in (NONE, HELD):
        return 0
    return 1 if ("Increase" in action_class or "Right" in action_class) else -1
