"""Attribution methods on tiny known functions: linear contributions, completeness, Shapley's
split of a pairwise interaction, window mean, batching, one compilation, the registry."""

import jax.numpy as jnp
import numpy as np
import pytest

from xuav_jax.explain import attribution as A
from xuav_jax.explain.text import OBSTACLE_MIN_VALUE, explanation_line, is_obstacle, ranking
from xuav_jax.sim import features

N = features.NUM_FEATURES
CONTRIBUTIONS = [m for m in A.METHODS if A.METHODS[m].uses_reference]


def _linear(w, b):
    w, b = jnp.asarray(w, jnp.float32), jnp.asarray(b, jnp.float32)
    return lambda x: x @ w.T + b


def _mlp(seed=0, width=16):
    """A small tanh MLP (29 -> width -> 2), smooth and with interactions."""
    rng = np.random.default_rng(seed)
    w1 = jnp.asarray(rng.normal(size=(N, width)) / np.sqrt(N), jnp.float32)
    w2 = jnp.asarray(rng.normal(size=(width, 2)) / np.sqrt(width), jnp.float32)
    return lambda x: jnp.tanh(jnp.tanh(x @ w1) @ w2)


@pytest.fixture(scope="module")
def xr():
    rng = np.random.default_rng(3)
    return (jnp.asarray(rng.uniform(-1, 1, N), jnp.float32), jnp.asarray(rng.uniform(-1, 1, N), jnp.float32))


@pytest.mark.parametrize("method", CONTRIBUTIONS)
def test_linear_contributions_are_weights_times_input_difference(method, xr):
    x, r = xr
    w = np.random.default_rng(1).normal(size=(2, N))
    got = A.METHODS[method](_linear(w, [0.3, -0.2]), x, r)
    np.testing.assert_allclose(np.asarray(got), w * np.asarray(x - r), rtol=1e-4, atol=1e-5)


def test_gradient_of_a_linear_model_is_its_weights(xr):
    w = np.random.default_rng(1).normal(size=(2, N))
    np.testing.assert_allclose(np.asarray(A.gradient(_linear(w, [0, 0]), *xr)), w, rtol=1e-5)


def test_shapley_sums_to_the_output_difference(xr):
    x, r = xr
    f = _mlp()
    phi = np.asarray(A.shapley(f, x, r))
    np.testing.assert_allclose(phi.sum(axis=1), np.asarray(f(x) - f(r)), atol=1e-5)


def test_integrated_gradients_complete_to_the_rule_error(xr):
    x, r = xr
    f = _mlp()
    ig = np.asarray(A.integrated_gradients(f, x, r, steps=64))
    np.testing.assert_allclose(ig.sum(axis=1), np.asarray(f(x) - f(r)), atol=2e-3)


def test_shapley_splits_a_pairwise_interaction_exactly(xr):
    """f = a.x + x_0 x_1: phi_0 = a_0 d_0 + d_0 (x_1 + r_1) / 2 (antithetic orders are exact for pairs)."""
    x, r = xr
    a = jnp.asarray(np.random.default_rng(2).normal(size=N), jnp.float32)

    def f(z):  # (..., 29) -> (..., 2), as a policy
        v = z @ a + z[..., 0] * z[..., 1]
        return jnp.stack([v, -v], axis=-1)

    phi = np.asarray(A.shapley(f, x, r, permutations=2))
    d = np.asarray(x - r)
    expect = np.asarray(a) * d
    expect[0] += d[0] * (x[1] + r[1]) / 2
    expect[1] += d[1] * (x[0] + r[0]) / 2
    np.testing.assert_allclose(phi[0], expect, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(phi[1], -expect, rtol=1e-4, atol=1e-5)


def test_occlusion_is_the_one_feature_deletion_effect(xr):
    x, r = xr
    f = _mlp()
    got = np.asarray(A.occlusion(f, x, r))
    for i in (0, 7, 28):
        np.testing.assert_allclose(got[:, i], np.asarray(f(x) - f(x.at[i].set(r[i]))), atol=1e-6)


def test_a_feature_at_its_reference_contributes_nothing(xr):
    x, r = xr
    x = x.at[5].set(r[5])
    for m in CONTRIBUTIONS:
        assert np.allclose(np.asarray(A.METHODS[m](_mlp(), x, r))[:, 5], 0.0, atol=1e-6), m


def test_window_attribution_is_the_mean_of_the_steps_and_batching_agrees():
    rng = np.random.default_rng(4)
    f = _mlp()
    windows = jnp.asarray(rng.uniform(0, 1, (3, 5, N)), jnp.float32)
    ref = jnp.asarray(rng.uniform(0, 1, N), jnp.float32)
    for m in A.METHODS:
        single = A.make_attribution(f, m, ref)
        per_step = np.mean([np.asarray(A.METHODS[m](f, s, ref)) for s in windows[1]], axis=0)
        np.testing.assert_allclose(np.asarray(single(windows[1])), per_step, rtol=1e-4, atol=1e-6)
        batched = A.make_batched_attribution(lambda p, o: f(o), m)(None, windows, jnp.broadcast_to(ref, (3, N)))
        np.testing.assert_allclose(np.asarray(batched), np.asarray(single(windows)), rtol=1e-4, atol=1e-6)


def test_attribution_compiles_once_per_shape():
    traces = []
    f = _mlp()

    def counted(x):
        traces.append(1)
        return f(x)

    attribute = A.make_attribution(counted, "integrated_gradients", np.zeros(N, np.float32))
    rng = np.random.default_rng(5)
    for _ in range(4):
        attribute(jnp.asarray(rng.uniform(0, 1, (5, N)), jnp.float32)).block_until_ready()
    n = len(traces)
    attribute(jnp.asarray(rng.uniform(0, 1, (5, N)), jnp.float32)).block_until_ready()
    assert n >= 1 and len(traces) == n  # traced on the first call only


def test_registry_and_references():
    with pytest.raises(ValueError, match="valid: gradient, gradient_x_input"):
        A.get_method("lime")
    mean = np.linspace(0.1, 0.9, N)
    np.testing.assert_allclose(A.reference_vector("mean", mean), mean, rtol=1e-6)
    vacant = A.reference_vector("vacant", mean)
    assert np.all(vacant[:features.NUM_DEPTH] == 0) and np.allclose(vacant[features.NUM_DEPTH:], mean[features.NUM_DEPTH:])
    with pytest.raises(ValueError, match="29 finite numbers"):
        A.reference_vector(np.zeros(28), mean)
    with pytest.raises(ValueError, match="unknown reference"):
        A.reference_vector("median", mean)
    with pytest.raises(ValueError, match="needs a reference"):
        A.make_attribution(_mlp(), "shapley")
    assert A.DEFAULT_METHOD in A.METHODS and A.DEFAULT_REFERENCE in A.REFERENCES


def test_obstacle_needs_a_value_beyond_the_depth_resolution():
    assert OBSTACLE_MIN_VALUE == pytest.approx(0.05)
    assert not is_obstacle(0.0) and not is_obstacle(0.049) and is_obstacle(0.05) and is_obstacle(0.6)
    contrib = np.zeros(N)
    contrib[features.NUM_DEPTH - 1] = 1.0  # Depth_55
    values = np.zeros(N)
    clean, _ = explanation_line("Yaw Rate", "Gradual Turn to Right", contrib, values)
    values[features.NUM_DEPTH - 1] = 0.01  # a vacant cell plus noise 20 cm inside the range
    assert explanation_line("Yaw Rate", "Gradual Turn to Right", contrib, values)[0] == clean
    assert clean.endswith("Vacant at Grid (5,5)")


def test_ranking_puts_the_supportive_features_first():
    a = np.zeros(N)
    a[[3, 10, 20]] = [0.5, -0.9, 0.2]
    assert list(ranking(a, +1)[:2]) == [3, 20] and ranking(a, +1)[-1] == 10
    assert ranking(a, -1)[0] == 10
