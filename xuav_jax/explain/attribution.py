"""Attribution methods: what each of the F features contributes to each action (paper IV).

``F`` is the observation's size (the depth grid's cells and four state features: 29 for the
default 5 x 5; :class:`xuav_jax.sim.features.FeatureLayout`); nothing here depends on the grid
but through the arrays' shapes.  A method maps one observation ``x`` (F,) and a reference ``r``
(F,) to an array (2, F): row ``a`` for action ``features.ACTION_NAMES[a]`` (``f_a`` the
deterministic action in [-1, 1]), column ``i`` for the layout's ``names[i]``.  The window's attribution is the
mean over the window's steps (the paper's moving window, Fig. 1); the text applies the
paper's sign rule and top-3 to it (:mod:`xuav_jax.explain.text`).

===================== ========================================================= ==========
method                what column ``i`` of row ``a`` is                         sums to
===================== ========================================================= ==========
``gradient``          ``d f_a / d x_i`` at ``x``: the paper's (Figs. 5-8); in    --
                      action per feature unit, no reference; its sign is the
                      sign of a slope, not of a contribution
``gradient_x_input``  ``d f_a / d x_i (x) * (x_i - r_i)``                        --
``integrated_``       ``(x_i - r_i) * mean_k d f_a / d x_i (r + a_k (x - r))``,  f(x)-f(r)
``gradients``         ``a_k = (k + 1/2) / steps`` (midpoint rule, Sundararajan    (to the
                      et al. 2017)                                               rule)
``smoothgrad``        ``mean_j d f_a / d x_i (x + e_j) * (x_i - r_i)``, ``e_j ~   --
                      N(0, (noise * span)^2)``, ``samples`` fixed draws (seed
                      0) so equal inputs give equal attributions (Smilkov et al.
                      2017, times the input difference)
``occlusion``         ``f_a(x) - f_a(x with x_i := r_i)``                        --
``shapley``           Shapley value of feature ``i`` in the game                 f(x)-f(r)
                      ``v(S) = f_a(x on S, r elsewhere)``, from ``permutations``  (exactly)
                      fixed random orders and their reverses (antithetic): exact
                      for any ``f`` whose interactions are at most pairwise
===================== ========================================================= ==========

Every method but ``gradient`` is a signed contribution in action units against the
reference: positive pushes ``f_a`` up (faster, or turning right).  Exact Shapley values
need ``2**F`` coalitions per step, hence the sampled orders (F + 1 policy calls each).

References (:func:`reference_vector`), from the recording being explained:

* ``"mean"``: every feature at its recording mean;
* ``"vacant"``: every depth cell vacant (0: nothing within 20 m), the four state features at
  their recording mean: an obstacle's contribution is then against its absence.

Everything here is pure and jittable; :func:`make_attribution` (one policy, one reference)
and :func:`make_batched_attribution` (parameters and per-window references as arguments,
batched over windows) return the jitted functions.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from xuav_jax.sim import features


def feature_span(num_features: int) -> np.ndarray:
    """Nominal span of each of ``num_features`` features (F,): depth cells and 2D Distance 1,
    Velocity 1, Relative Yaw and Yaw Rate 2 (they lie in [-1, 1]); scales SmoothGrad's and the
    trust suite's input noise."""
    span = np.ones(num_features)
    span[[features.RELATIVE_YAW, features.YAW_RATE]] = 2.0
    return span


# ------------------------------------------------------------------ one step: (f, x, r) -> (A, F)

def gradient(f: Callable, x: jax.Array, r: jax.Array) -> jax.Array:
    """The paper's attribution: the Jacobian ``d f / d x`` (A, F) at ``x``; ``r`` is unused."""
    del r
    return jax.jacobian(f)(x)


def gradient_x_input(f: Callable, x: jax.Array, r: jax.Array) -> jax.Array:
    """Gradient times input difference: ``J(x) * (x - r)`` (A, F)."""
    return jax.jacobian(f)(x) * (x - r)


def integrated_gradients(f: Callable, x: jax.Array, r: jax.Array, steps: int = 32) -> jax.Array:
    """Integrated gradients from ``r`` to ``x`` (A, F), midpoint rule with ``steps`` points."""
    alphas = (jnp.arange(steps, dtype=x.dtype) + 0.5) / steps
    path = r + alphas[:, None] * (x - r)
    return jnp.mean(jax.vmap(jax.jacobian(f))(path), axis=0) * (x - r)


def smoothgrad(f: Callable, x: jax.Array, r: jax.Array, samples: int = 16, noise: float = 0.1) -> jax.Array:
    """SmoothGrad times input difference (A, F): the Jacobian averaged over ``samples``
    fixed Gaussian draws of size ``noise`` times :func:`feature_span`, times ``x - r``."""
    eps = jax.random.normal(jax.random.PRNGKey(0), (samples, x.shape[-1]), x.dtype)
    eps = eps * jnp.asarray(noise * feature_span(x.shape[-1]), x.dtype)
    return jnp.mean(jax.vmap(jax.jacobian(f))(x + eps), axis=0) * (x - r)


def occlusion(f: Callable, x: jax.Array, r: jax.Array) -> jax.Array:
    """``f(x) - f(x with feature i at r_i)`` for every ``i`` (A, F): F + 1 policy calls."""
    n = x.shape[-1]
    occluded = jnp.where(jnp.eye(n, dtype=bool), r, x)  # row i: x with feature i at the reference
    return (f(x)[None, :] - f(occluded)).T


@functools.lru_cache(maxsize=8)
def antithetic_orders(n: int, permutations: int, seed: int = 0) -> np.ndarray:
    """``permutations`` random orders of ``n`` features followed by their reverses (2P, n)."""
    rng = np.random.default_rng(seed)
    orders = np.stack([rng.permutation(n) for _ in range(permutations)])
    return np.concatenate([orders, orders[:, ::-1]])


def shapley(f: Callable, x: jax.Array, r: jax.Array, permutations: int = 8) -> jax.Array:
    """Sampled Shapley values (A, F) of the game ``v(S) = f(x on S, r elsewhere)``.

    Along each order the features switch from ``r`` to ``x`` one at a time and each gets the
    change it causes; each order's gains sum to ``f(x) - f(r)``, so their mean does too.
    ``2 * permutations * (F + 1)`` policy calls.
    """
    n = x.shape[-1]
    ranks = np.argsort(antithetic_orders(n, permutations), axis=1)  # ranks[p, i]: position of i in order p
    on = ranks[:, None, :] < np.arange(n + 1)[None, :, None]  # (2P, n + 1, n): first j features of order p
    values = f(jnp.where(on, x, r))  # (2P, n + 1, A)
    gains = values[:, 1:] - values[:, :-1]  # (2P, n, A): gain of the j-th feature of order p
    return jnp.mean(jnp.take_along_axis(gains, ranks[:, :, None], axis=1), axis=0).T


# ------------------------------------------------------------------ the registry

@dataclasses.dataclass(frozen=True)
class Method:
    """One attribution method: its step function and what its numbers mean."""

    name: str
    step: Callable  # (f, x (F,), r (F,), **options) -> (A, F)
    units: str
    uses_reference: bool
    summary: str
    options: dict = dataclasses.field(default_factory=dict)

    def __call__(self, f: Callable, x: jax.Array, r: jax.Array) -> jax.Array:
        return self.step(f, x, r, **self.options)


METHODS = {m.name: m for m in (
    Method("gradient", gradient, "action per feature unit", False, "the paper's window-mean gradient"),
    Method("gradient_x_input", gradient_x_input, "action", True, "gradient times (input - reference)"),
    Method("integrated_gradients", integrated_gradients, "action", True,
           "integrated gradients from the reference, 32 midpoints", {"steps": 32}),
    Method("smoothgrad", smoothgrad, "action", True,
           "SmoothGrad (16 draws, 10% of the span) times (input - reference)", {"samples": 16, "noise": 0.1}),
    Method("occlusion", occlusion, "action", True, "action change when one feature is set to the reference"),
    Method("shapley", shapley, "action", True,
           "sampled Shapley values against the reference (8 orders + reverses)", {"permutations": 8}),
)}
REFERENCES = ("mean", "vacant")

# Chosen by the numbers of xuav_jax/explain/trust.py (results/explanation_trust.md):
# the most bars passed, then the nearest to the rest.  ``--method gradient`` is the paper's.
DEFAULT_METHOD = "occlusion"
DEFAULT_REFERENCE = "mean"


def get_method(name: str) -> Method:
    """The registered method ``name``; ``ValueError`` naming the valid ones otherwise."""
    if name not in METHODS:
        raise ValueError(f"unknown attribution method {name!r}; valid: {', '.join(METHODS)}")
    return METHODS[name]


def reference_vector(name_or_values, recording_mean: np.ndarray,
                     layout: features.FeatureLayout | None = None) -> np.ndarray:
    """The reference (F,) float32: ``"mean"``, ``"vacant"`` or F numbers.

    ``recording_mean`` (F,) is the mean of the explained recording's features
    (:func:`xuav_jax.flight.recording.recording_mean`; its size is F; ``layout``, when given,
    names them in messages).  ``ValueError`` for an unknown name or a
    vector that is not F finite numbers.
    """
    mean = np.asarray(recording_mean, np.float64)
    n = mean.size
    num_depth = n - len(features.STATE_FEATURES)
    if isinstance(name_or_values, str):
        if name_or_values == "mean":
            return mean.astype(np.float32)
        if name_or_values == "vacant":
            return np.concatenate([np.zeros(num_depth), mean[num_depth:]]).astype(np.float32)
        raise ValueError(f"unknown reference {name_or_values!r}; valid: {', '.join(REFERENCES)} or "
                         f"{n} comma-separated numbers")
    values = np.asarray(name_or_values, np.float64).reshape(-1)
    if values.shape != (n,) or not np.all(np.isfinite(values)):
        names = f" ({layout.names[0]} .. {layout.names[-1]})" if layout is not None else ""
        raise ValueError(f"a reference needs {n} finite numbers, one per feature{names}, got {values.size}")
    return values.astype(np.float32)


# ------------------------------------------------------------------ windows

def window_attribution(f: Callable, obs_window: jax.Array, reference: jax.Array, method: str | Method) -> jax.Array:
    """Mean over the window's steps of ``method`` (A, F); ``obs_window`` (window, F)."""
    m = get_method(method) if isinstance(method, str) else method
    per_step = jax.vmap(lambda x: m(f, x, reference))(obs_window)
    return jnp.mean(per_step, axis=0)


def make_attribution(policy_fn: Callable, method: str = DEFAULT_METHOD, reference=None) -> Callable:
    """Jitted ``obs_windows (..., window, F) -> (..., 2, F)`` for one policy and reference.

    ``reference`` (F,) is required by every method but ``gradient`` (which reads none: zeros).
    """
    m = get_method(method)
    if reference is None:
        if m.uses_reference:
            raise ValueError(f"method {m.name!r} needs a reference")
    else:
        reference = jnp.asarray(reference_vector(np.asarray(reference), np.zeros(np.size(reference))))

    @jax.jit
    def attribute(obs_windows: jax.Array) -> jax.Array:
        ref = jnp.zeros(obs_windows.shape[-1], jnp.float32) if reference is None else reference
        lead = obs_windows.shape[:-2]
        flat = obs_windows.reshape((-1,) + obs_windows.shape[-2:])
        out = jax.vmap(lambda w: window_attribution(policy_fn, w, ref, m))(flat)
        return out.reshape(lead + out.shape[1:])

    return attribute


def make_batched_attribution(apply_fn: Callable, method: str) -> Callable:
    """Jitted ``(params, obs_windows (B, window, F), references (B, F)) -> (B, 2, F)``.

    ``apply_fn(params, obs)`` is the policy; passing ``params`` as an argument lets one
    compiled function explain randomised copies of the policy (the trust suite).
    """
    m = get_method(method)

    @jax.jit
    def attribute(params, obs_windows: jax.Array, references: jax.Array) -> jax.Array:
        f = functools.partial(apply_fn, params)
        return jax.vmap(lambda w, r: window_attribution(f, w, r, m))(obs_windows, references)

    return attribute


def make_window_gradients(policy_fn: Callable) -> Callable:
    """Jitted ``obs_window (window, F) -> mean gradients (2, F)``: the paper's attribution.

    Row 0 is d(velocity action)/d(features), row 1 d(yaw-rate action)/d(features).
    """
    return make_attribution(policy_fn, "gradient")
