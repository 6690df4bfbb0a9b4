"""Frame in, command and explanation out: :class:`Pilot`.

Each frame (depth image + goal + odometry) becomes the features (:mod:`xuav_jax.deploy`),
the deterministic action of the policy, its command (``v = (a0 + 1) / 2 * 8`` m/s, ``omega =
a1 * 80`` deg/s, positive = right) and the explanation of the window of the last ``window``
frames (paper IV: 5 = 0.5 s at 10 Hz), by the explanation machinery itself
(:func:`xuav_jax.explain.explain_window`; its convention: the window's depth cells read
obstacle or vacant at its first frame).  Until ``window`` frames have come there is no
explanation.  Timings per frame: features, policy, explanation (seconds).
"""

from __future__ import annotations

import collections
import dataclasses
import time
from typing import Callable

import numpy as np

from xuav_jax.sim import features


@dataclasses.dataclass
class Frame:
    """What one frame gave."""

    step: int
    obs: np.ndarray  # (F,)
    action: np.ndarray  # (2,) in [-1, 1]
    velocity: float  # m/s
    yaw_rate_deg: float  # deg/s, positive = right
    explanation: object  # xuav_jax.explain.WindowExplanation of the last `window` frames, or None
    seconds: dict  # features, policy, explanation

    def line(self) -> str:
        """``step 12: 5.31 m/s, +12.4 deg/s | <explanation of steps 8-12>``."""
        head = f"step {self.step:4d}: {self.velocity:5.2f} m/s, {self.yaw_rate_deg:+6.1f} deg/s"
        if self.explanation is None:
            return head + " | (explanations from the window's last frame on)"
        e = self.explanation
        return head + f" | steps {self.step - e.size + 1}-{self.step}: " + "; ".join(e.lines)


class Pilot:
    """The deterministic policy and its explanation over the last ``window`` frames, one frame at a time.

    ``policy_fn(obs (..., F)) -> action (..., 2)`` (:func:`xuav_jax.flight.policy.load`),
    ``grid`` a :class:`~xuav_jax.deploy.DepthGrid` (its camera's depth grid gives ``F``),
    ``reference`` (F,) what the attribution
    ``method`` measures against (any but ``gradient`` needs one).
    """

    def __init__(self, policy_fn: Callable, grid, reference=None, method: str | None = None, window: int = 5,
                 goal_distance: float = features.GOAL_DISTANCE):
        import jax

        from xuav_jax.explain.attribution import DEFAULT_METHOD, make_attribution

        self.grid, self.window, self.goal_distance = grid, int(window), goal_distance
        self.layout = grid.camera.layout
        self.method = method or DEFAULT_METHOD
        self._act = jax.jit(policy_fn)
        self._attribute = make_attribution(policy_fn, self.method, reference)
        self._obs = collections.deque(maxlen=self.window)
        self._actions = collections.deque(maxlen=self.window)
        self.steps = 0
        # compile both now, not on the first frames
        zero = np.zeros(self.layout.num_features, np.float32)
        np.asarray(self._act(zero))
        np.asarray(self._attribute(np.zeros((self.window, self.layout.num_features), np.float32)))

    def reset(self) -> None:
        """A new flight: the window starts empty."""
        self._obs.clear()
        self._actions.clear()
        self.steps = 0

    def __call__(self, image, goal, xy, yaw, speed, yaw_rate) -> Frame:
        """One frame: depth image (metres, the grid's shape) and odometry (see
        :func:`xuav_jax.deploy.state_features`) -> :class:`Frame`."""
        from xuav_jax.deploy import observation
        from xuav_jax.explain import explain_window
        from xuav_jax.explain.classes import velocity_command, yaw_rate_command_deg

        t0 = time.perf_counter()
        obs = observation(self.grid, image, goal, xy, yaw, speed, yaw_rate, self.goal_distance)
        t1 = time.perf_counter()
        action = np.asarray(self._act(obs))
        t2 = time.perf_counter()
        self._obs.append(obs)
        self._actions.append(action)
        explanation = None
        if len(self._obs) == self.window:
            explanation = explain_window(self._attribute, np.stack(self._obs), np.stack(self._actions), 0, self.window,
                                         layout=self.layout)
        t3 = time.perf_counter()
        frame = Frame(self.steps, obs, action, float(velocity_command(action[0])), float(yaw_rate_command_deg(action[1])),
                      explanation, {"features": t1 - t0, "policy": t2 - t1, "explanation": t3 - t2})
        self.steps += 1
        return frame
