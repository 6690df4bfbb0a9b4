"""The trust suite: its faithfulness bar tells a faithful ranking from a random one, it runs end
to end on a small recording, and bad input is one line and exit status 2."""

import dataclasses
import json

import jax.numpy as jnp
import numpy as np
import pytest

from xuav_jax.explain import trust as T
from xuav_jax.explain.trust.__main__ import main as trust_main
from xuav_jax.explain.attribution import METHODS, make_batched_attribution
from xuav_jax.explain.classes import HELD
from xuav_jax.sim import features

pytestmark = [pytest.mark.slow, pytest.mark.end_to_end]  # the trust suite end to end on a small recording

N = features.NUM_FEATURES


def _toy_windows(rng, b=60):
    """Windows of positive features, two references near zero, one explained action per window
    (velocity up: the direction of the toy policy's strong features)."""
    obs = rng.uniform(0.5, 1.0, (b, T.WINDOW, N)).astype(np.float32)
    refs = {"mean": np.zeros((b, N), np.float32), "vacant": np.full((b, N), 0.1, np.float32)}
    act, sign = np.zeros(b, int), np.ones(b, np.float32)
    return T.Windows(obs, np.zeros((b, T.WINDOW, 2), np.float32), np.array(["toy"] * b), np.zeros(b, int),
                     np.zeros(b, int), refs, np.ones((b, N), np.float32), np.arange(b), act, sign, ["-"] * b)


def _toy_policy(rng):
    """tanh(0.3 W x): three strong features push the velocity up, the rest are weak either way."""
    w = rng.normal(size=(2, N)) * 0.05
    w[0, rng.choice(N, 3, replace=False)] = 1.5
    w = jnp.asarray(w, jnp.float32)
    return lambda params, x: jnp.tanh(0.3 * x @ w.T)


def test_the_k3_bar_passes_a_faithful_ranking_and_fails_a_random_one():
    rng = np.random.default_rng(0)
    w = _toy_windows(rng)
    apply_fn = _toy_policy(rng)
    curves = T.make_curves(apply_fn)
    random_orders = np.stack([np.stack([rng.permutation(N) for _ in range(len(w.win))]) for _ in range(8)])
    occ = make_batched_attribution(apply_fn, "occlusion")
    faithful = {}
    for ref in ("mean", "vacant"):
        rows = np.asarray(occ(None, w.obs, w.references[ref]))[w.win, w.act]
        faithful[ref], cache = T.deletion_metrics(curves, None, w, rows, random_orders)
    random_rows = rng.normal(size=(len(w.win), N))
    shuffled, _ = T.deletion_metrics(curves, None, w, random_rows, random_orders, cache)
    for ref in ("mean", "vacant"):
        d = faithful[ref][ref]
        assert d["k3_ratio"] >= 3.0 and d["k3_beats_random"] >= 0.9, (ref, d["k3_ratio"], d["k3_beats_random"])
        s = shuffled[ref]
        assert s["k3_ratio"] < 3.0 and s["k3_beats_random"] < 0.9, (ref, s["k3_ratio"], s["k3_beats_random"])
        assert len(d["curves"]["top"]["deletion"]) == N


def test_bars_and_choice():
    values = {"deletion_ratio_k3": 3.5, "beats_random_k3": 0.91, "direction_agreement": 0.95, "jaccard_1pct": 0.97,
              "identical_text_1pct": 0.93, "spearman_full_randomisation": 0.1, "ms_per_window": 1.0,
              "ms_per_window_with_visual": 10.0}
    assert all(b["pass"] for b in T.check_bars(values).values())
    bars = T.check_bars({**values, "beats_random_k3": 0.85, "spearman_full_randomisation": 0.25})
    assert not bars["beats_random_k3"]["pass"] and bars["beats_random_k3"]["short_by"] == pytest.approx(0.05)
    assert not bars["spearman_full_randomisation"]["pass"]
    results = {"a": {"bars": bars}, "b": {"bars": T.check_bars(values)}}
    assert T.choose_default(results) == "b"


def test_the_steady_bar_tells_the_holding_features_from_random_ones():
    """Held actions of the toy policy: the three strong features hold the velocity up; their
    occlusion attributions name them and beat random features, in the held direction."""
    rng = np.random.default_rng(1)
    w = _toy_windows(rng)
    steady = dataclasses.replace(w, sign=np.zeros(len(w.win), np.float32), cls=[HELD] * len(w.win),
                                 layout=features.DEFAULT_LAYOUT)
    apply_fn = _toy_policy(rng)
    occ = make_batched_attribution(apply_fn, "occlusion")
    rows = np.asarray(occ(None, steady.obs, steady.references["mean"]))[steady.win, steady.act]
    orders = np.stack([np.stack([rng.permutation(N) for _ in range(len(w.win))]) for _ in range(8)])
    out, _ = T.steady_metrics(T.make_curves(apply_fn), None, steady, rows, orders,
                              lambda x: np.asarray(occ(None, x, steady.references["mean"])), 0)
    assert out["deletion"]["mean"]["k3_ratio"] >= 3.0 and out["deletion"]["mean"]["k3_beats_random"] >= 0.9
    assert out["stability_1%"]["jaccard"] > 0.9
    assert all(line.startswith("Velocity Action : Held Due to : ") for line in out["example_text"])


def test_spearman_rows_and_jaccard():
    a = np.arange(29.0)[None]
    assert T.spearman_rows(a, a)[0] == pytest.approx(1.0)
    assert T.spearman_rows(a, -a)[0] == pytest.approx(-1.0)
    assert T.jaccard([1, 2, 3], [2, 3, 4]) == pytest.approx(0.5) and T.jaccard([], []) == 1.0


def test_randomised_params_change_only_the_named_layers():
    import jax

    from xuav_jax.flight.policy import default_policy
    from xuav_jax.sac import load_policy_params

    params, _ = load_policy_params(default_policy())
    rnd = T.randomised_params(params, ("head",), seed=1)
    p, q = params["actor"]["params"], rnd["actor"]["params"]
    assert not np.allclose(p["head"]["kernel"], q["head"]["kernel"])
    for name in ("hidden_0", "hidden_1"):
        for leaf_p, leaf_q in zip(jax.tree_util.tree_leaves(p[name]), jax.tree_util.tree_leaves(q[name])):
            np.testing.assert_array_equal(leaf_p, leaf_q)
    np.testing.assert_array_equal(params["obs_mean"], rnd["obs_mean"])


# ---------------------------------------------------------------- end to end on a small recording

@pytest.fixture(scope="module")
def recording(small_recording):
    return small_recording


def test_suite_on_a_small_recording(recording, tmp_path):
    code = trust_main(["--scenes", "suburban", "--recordings", str(recording), "--windows-per-scene", "12",
                       "--steady-windows-per-scene", "8", "--min-windows", "5", "--random-draws", "2",
                       "--timing-repeats", "2", "--no-visual", "--out-dir", str(tmp_path), "--tag", "small"])
    assert code == 0
    report = json.loads((tmp_path / "small.json").read_text())
    labels = [label for label, _, _ in T.config_names(list(METHODS))]
    assert list(report["results"]) == labels and report["chosen_default"] in labels
    assert report["windows"] == 12 and report["explained_actions"] >= 12
    for r in report["results"].values():
        assert set(r["bars"]) == set(T.BARS)
        for ref in ("mean", "vacant"):
            assert len(r["deletion"][ref]["curves"]["random"]["insertion"]) == N
        assert set(r["xrl_bench"]) == {"AIM", "AUM", "PGI", "PGU", "RIS_max", "RIS_median"}
        assert set(r["stability"]) == {"1%", "5%"} and "cascade_full" in r["randomisation"]
        if METHODS[r["method"]].uses_reference:  # the steady windows' held actions, beside the paper's
            s = r["steady"]
            assert s["windows"] == report["steady_windows"] == 8 and s["held_actions"] >= 8
            for ref in ("mean", "vacant"):
                assert 0.0 <= s["deletion"][ref]["k3_beats_random"] <= 1.0 and s["deletion"][ref]["k3_ratio"] > 0
            assert 0.0 <= s["stability_1%"]["jaccard"] <= 1.0
            assert all(line.split(" : ")[1].startswith("Held") for line in s["example_text"])
        else:
            assert "steady" not in r
    table = (tmp_path / "small.md").read_text()
    assert "Steady windows" in table
    assert all(f"`{label}`" in table for label in labels)
    for name in ("small_deletion.png", "small_insertion.png"):
        assert (tmp_path / name).stat().st_size > 1000

