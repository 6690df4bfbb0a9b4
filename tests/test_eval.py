"""Evaluation: Table I counts, determinism, the recording explanations read, the straight baseline."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from xuav_jax.flight.table import evaluate, format_table
from xuav_jax.sim import features
from xuav_jax.sim.env import EnvConfig

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def straight_runs(tmp_path_factory):
    a = tmp_path_factory.mktemp("a")
    b = tmp_path_factory.mktemp("b")
    row_a = evaluate(EnvConfig(scene="urban"), 12, 3, "straight", None, a, quiet=True, plot=True)
    row_b = evaluate(EnvConfig(scene="urban"), 12, 3, "straight", None, b, quiet=True, plot=False)
    return row_a, row_b, a, b


def test_counts_add_up_and_table_format(straight_runs):
    row, _, out, _ = straight_runs
    assert sum(row["counts"].values()) == row["episodes"] == 12
    table = format_table([row])
    header, line = table.splitlines()
    assert header.split(" | ")[1:] == ["Success", "Fail: Obstacle", "Fail: Time-limit", "Fail: Out of bounds", "Success Rate"]
    assert line.rstrip().endswith(f"{100 * row['success_rate']:.1f}%")
    assert json.loads((out / "table_straight.json").read_text())["counts"] == row["counts"]
    assert (out / "topview_straight.png").stat().st_size > 10_000


def test_same_seed_same_results(straight_runs):
    row_a, row_b, a, b = straight_runs
    assert row_a["counts"] == row_b["counts"]
    za, zb = np.load(a / "episodes_straight.npz"), np.load(b / "episodes_straight.npz")
    np.testing.assert_array_equal(za["xy"], zb["xy"])
    np.testing.assert_array_equal(za["outcome"], zb["outcome"])


def test_recording_holds_what_explanations_need(straight_runs):
    _, _, a, _ = straight_runs
    z = np.load(a / "episodes_straight.npz")
    t, n, f = z["obs"].shape
    assert (n, f) == (12, 29) and z["action"].shape == (t, n, 2)
    assert z["xy"].shape == (t + 1, n, 2) and z["yaw"].shape == (t + 1, n) and z["goal"].shape == (n, 2)
    assert z["length"].max() <= t and z["length"].min() >= 1
    # obs[t] is what the policy saw at pose t: its distance feature matches the recorded position.
    k = int(np.argmax(z["length"]))
    for step in (0, int(z["length"][k]) // 2, int(z["length"][k]) - 1):
        dist = np.linalg.norm(z["goal"][k] - z["xy"][step, k]) / features.GOAL_DISTANCE
        assert z["obs"][step, k, features.IDX_DISTANCE] == pytest.approx(dist, abs=1e-4)
    assert set(z["outcome"]) <= {1, 2, 3, 4}


def test_straight_baseline_flies_straight(straight_runs):
    _, _, a, _ = straight_runs
    z = np.load(a / "episodes_straight.npz")
    for k in range(z["goal"].shape[0]):
        n = int(z["length"][k])
        xy, goal = z["xy"][: n + 1, k], z["goal"][k]
        moved = np.linalg.norm(xy, axis=1) > 0.5  # after the turn in place
        u = goal / np.linalg.norm(goal)
        lateral = np.abs(xy[moved, 0] * u[1] - xy[moved, 1] * u[0])
        assert lateral.max(initial=0.0) < 0.5, f"episode {k} left the straight line by {lateral.max():.2f} m"


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "xuav_jax.eval", *args], capture_output=True, text=True, cwd=ROOT)
