"""Explanations: known gradients -> known top-3 and sentences, action classes, flood fill, round trip."""

import jax.numpy as jnp
import numpy as np
import pytest

from xuav_jax.explain import explain_window
from xuav_jax.explain.attribution import make_window_gradients
from xuav_jax.explain.classes import (
    HELD,
    NONE,
    classify_velocity,
    classify_yaw,
    heading_held,
    velocity_command,
    velocity_held,
    window_classes,
)
from xuav_jax.explain.text import describe, explanation_line, held_line, top_features
from xuav_jax.explain.visual import VACANT_COLOUR, VisualConfig, flood_fill, seed_pixel, vacant_cells, visual_rgb
from xuav_jax.sim import features

F = {name: i for i, name in enumerate(features.FEATURE_NAMES)}


def _linear_policy(weights: np.ndarray):
    """action = tanh(W x): its gradient at x = 0 is exactly W."""
    w = jnp.asarray(weights, jnp.float32)
    return lambda obs: jnp.tanh(obs @ w.T)


def test_window_gradients_of_a_linear_policy_are_its_weights():
    rng = np.random.default_rng(0)
    w = rng.normal(size=(2, 29))
    grads = make_window_gradients(_linear_policy(w))(jnp.zeros((5, 29)))
    np.testing.assert_allclose(np.asarray(grads), w, rtol=1e-5, atol=1e-6)
    # Averaged over the window: at x != 0 the tanh slope enters, mean over steps.
    obs = rng.normal(size=(5, 29)).astype(np.float32) * 0.1
    expect = np.mean([(1 - np.tanh(o @ w.T) ** 2)[:, None] * w for o in obs], axis=0)
    np.testing.assert_allclose(np.asarray(make_window_gradients(_linear_policy(w))(obs)), expect, rtol=1e-4, atol=1e-6)


def test_top3_sign_rule_and_paper_sentences():
    w = np.zeros((2, 29))
    # Velocity: the paper's Fig. 7c: Relative Yaw, Obstacle at Grid (2,3) and Grid (3,3), all negative.
    w[0, F["Relative Yaw"]] = -0.9
    w[0, F["Depth_23"]] = -0.7
    w[0, F["Depth_33"]] = -0.5
    w[0, F["Depth_44"]] = +2.0  # positive: ignored for a decrease
    # Yaw rate: 2D Distance, Vacant at Grid (1,2) and Obstacle at Grid (3,4), negative (left turn).
    w[1, F["2D Distance"]] = -0.8
    w[1, F["Depth_12"]] = -0.6
    w[1, F["Depth_34"]] = -0.4
    w[1, F["Velocity"]] = +1.0
    values = np.zeros(29)
    values[F["Depth_23"]] = 0.4
    values[F["Depth_33"]] = 0.3
    values[F["Depth_34"]] = 0.2  # Depth_12 stays 0: vacant
    line, chosen = explanation_line("Velocity", "Gradual Decrease", w[0], values)
    assert line == "Velocity Action : Gradual Decrease Due to : Relative Yaw, Obstacle at Grid (2,3) and Grid (3,3)"
    assert chosen == [F["Relative Yaw"], F["Depth_23"], F["Depth_33"]]
    line, _ = explanation_line("Yaw Rate", "Rapid Turn to Left", w[1], values)
    assert line == "Yaw Rate Action : Rapid Turn to Left Due to : 2D Distance, Vacant at Grid (1,2) and Obstacle at Grid (3,4)"
    assert explanation_line("Velocity", NONE, w[0], values) == ("Velocity Action : -", [])
    # Increase / right turn: only positive gradients count.
    assert top_features(w[0], +1) == [F["Depth_44"]]
    assert describe([F["Depth_33"], F["Depth_12"], F["Depth_34"]], np.zeros(29)) == \
        "Vacant at Grid (3,3), Grid (1,2) and Grid (3,4)"


def test_explain_window_end_to_end_with_known_policy():
    w = np.zeros((2, 29))
    w[1, F["Relative Yaw"]] = 1.0
    w[1, F["Depth_31"]] = 0.8
    w[1, F["Depth_11"]] = 0.6
    obs = np.zeros((10, 29), np.float32)
    obs[:, F["Depth_31"]] = 0.5
    obs[:, F["Depth_11"]] = 0.25
    actions = np.zeros((10, 2), np.float32)
    actions[:, 0] = -0.5  # constant velocity: '-'
    actions[:, 1] = 0.3  # 24 deg/s right: gradual turn to right
    e = explain_window(make_window_gradients(_linear_policy(w)), obs, actions, 3)
    assert e.lines == ["Velocity Action : -",
                       "Yaw Rate Action : Gradual Turn to Right Due to : Relative Yaw, Obstacle at Grid (3,1) and Grid (1,1)"]


@pytest.mark.parametrize("v, expected", [
    ([2.0, 2.1, 2.3, 2.4, 2.6], "Gradual Increase"),
    ([2.0, 2.8, 3.5, 4.0, 4.4], "Rapid Increase"),
    ([5.0, 4.9, 4.7, 4.6, 4.5], "Gradual Decrease"),
    ([6.0, 5.0, 4.2, 3.9, 3.5], "Rapid Decrease"),
    ([2.0, 2.5, 1.9, 2.6, 2.8], NONE),  # dips below the start: not an increase
    ([3.0, 3.05, 3.02, 3.06, 3.1], NONE),  # too small to distinguish
])
def test_velocity_classes(v, expected):
    assert classify_velocity(np.array(v)) == expected


@pytest.mark.parametrize("w, expected", [
    ([60, 55, 70, 65, 50], "Rapid Turn to Right"),
    ([20, 15, 25, 18, 22], "Gradual Turn to Right"),
    ([-20, -15, -25, -18, -22], "Gradual Turn to Left"),
    ([-60, -55, -70, -65, -50], "Rapid Turn to Left"),
    ([20, 15, -3, 18, 22], NONE),  # changes sign
    ([2, 3, 1, 2, 3], NONE),  # too small
])
def test_yaw_classes(w, expected):
    assert classify_yaw(np.array(w, float)) == expected


def test_held_classes_use_the_papers_thresholds():
    assert velocity_held(np.array([5.3, 4.9, 5.15, 5.1, 5.13]))  # ends 0.17 m/s from where it began
    assert not velocity_held(np.array([3.0, 3.1, 2.9, 3.25, 3.25]))  # ends 0.25 m/s away, not steadily: '-'
    assert heading_held(np.array([12.0, -8.0, 0.0, 4.9, 1.0]))  # a mean of 2 deg/s
    assert not heading_held(np.array([-3.9, -12.0, -7.8, -8.8, -7.8]))  # a mean of -8 deg/s, not a turn at every step
    steady = np.zeros((5, 2))  # 4 m/s, no turn
    assert window_classes(steady) == {"Velocity": HELD, "Yaw Rate": HELD}
    wavering = steady.copy()
    wavering[:, 1] = np.radians([-3.9, -12.0, -7.8, -8.8, -7.8]) / features.OMEGA_MAX  # no turn, not held: '-'
    assert window_classes(wavering) == {"Velocity": HELD, "Yaw Rate": NONE}
    turning = steady.copy()
    turning[:, 1] = 0.3  # a gradual right turn: the paper's window, its classes unchanged
    assert window_classes(turning) == {"Velocity": NONE, "Yaw Rate": "Gradual Turn to Right"}


def test_held_line_names_what_holds_the_action_away_from_the_reference():
    c = np.zeros(29)
    c[F["Depth_33"]] = 0.30  # these hold the velocity up (the contributions sum positive)
    c[F["Depth_23"]] = 0.20
    c[F["Relative Yaw"]] = 0.10
    c[F["Velocity"]] = -0.05
    values = np.zeros(29)  # every cell vacant
    line, chosen = held_line("Velocity", c, values)
    assert line == "Velocity Action : Held Due to : Vacant at Grid (3,3), Grid (2,3) and Relative Yaw"
    assert chosen == [F["Depth_33"], F["Depth_23"], F["Relative Yaw"]]
    line, chosen = held_line("Yaw Rate", -c, values)  # held the other way: the negative ones
    assert chosen == [F["Depth_33"], F["Depth_23"], F["Relative Yaw"]]
    assert held_line("Velocity", c, values, contributions=False) == ("Velocity Action : Held", [])


def test_explain_window_keeps_the_papers_lines_and_explains_steady_windows():
    w = np.zeros((2, 29))
    w[0, F["Depth_33"]] = 0.8
    w[1, F["Relative Yaw"]] = -0.5
    attribute = make_window_gradients(_linear_policy(w))
    obs = np.full((10, 29), 0.1, np.float32)
    steady = np.zeros((10, 2), np.float32)
    e = explain_window(attribute, obs, steady, 2, contributions=True)
    assert e.steady and not e.distinguishable and e.classes == {"Velocity": HELD, "Yaw Rate": HELD}
    assert e.lines[0] == "Velocity Action : Held Due to : Obstacle at Grid (3,3)"
    assert e.lines[1] == "Yaw Rate Action : Held Due to : Relative Yaw"
    assert explain_window(attribute, obs, steady, 2).lines == ["Velocity Action : Held", "Yaw Rate Action : Held"]
    turning = steady.copy()
    turning[:, 1] = 0.3
    e = explain_window(attribute, obs, turning, 2, contributions=True)
    assert e.lines[0] == "Velocity Action : -" and e.distinguishable and not e.steady


def test_chosen_vacant_cells_are_drawn():
    image = np.full((45, 180), np.inf)
    image[:, :36] = 8.0  # column 1 of the 5 x 5 grid: an obstacle; the rest vacant
    values = np.zeros(29)
    values[F["Depth_31"]] = 0.6
    chosen = [F["Depth_33"], F["Depth_31"], F["Relative Yaw"]]
    assert vacant_cells(chosen, values) == [F["Depth_33"]]
    rgb = visual_rgb(image, {}, vacant=vacant_cells(chosen, values))
    green = (np.array(VACANT_COLOUR) * 255).astype(np.uint8)
    cell = rgb[19:26, 73:107]  # inside cell (3,3)
    assert (cell == green).all(axis=-1).all()
    assert not (rgb[:9, 73:107] == green).all(axis=-1).any()  # cell (1,3): vacant but not chosen, sky blue


def test_velocity_command_scale():
    np.testing.assert_allclose(velocity_command(np.array([-1.0, 0.0, 1.0])), [0.0, 4.0, 8.0])


def test_flood_fill_separates_two_objects():
    img = np.full((30, 60), np.inf)
    img[5:25, 5:20] = 8.0 + np.linspace(0, 1.0, 15)[None, :]  # object A: a slanted face
    img[10:28, 30:50] = 14.0  # object B
    img[10:28, 28:30] = 11.0  # a nearer post touching B: a depth jump separates them
    a = flood_fill(img, (10, 10), abs_tol=0.6, rel_tol=0.05)
    b = flood_fill(img, (15, 40), abs_tol=0.6, rel_tol=0.05)
    assert a.sum() == 20 * 15 and not a[:, 25:].any()
    assert b.sum() == 18 * 20 and not b[:, :30].any()
    assert flood_fill(img, (0, 0), 0.6, 0.05).sum() == 0  # a vacant seed fills nothing


def test_feature_value_to_depth_to_pixel_round_trip():
    rows, cols = 15 * 3, 60 * 3
    rng = np.random.default_rng(1)
    img = rng.uniform(3.0, 25.0, (rows, cols))
    img[img > 20] = np.inf
    cell = (3, 4)
    r0, c0 = 2 * rows // 5, 3 * cols // 5
    block = img[r0:r0 + rows // 5, c0:c0 + cols // 5]
    d = np.min(block)
    value = float(features.depth_to_feature(d))
    assert float(features.feature_to_depth(value)) == pytest.approx(d, abs=1e-9)
    i, j = seed_pixel(img, cell, value, VisualConfig())
    assert img[i, j] == pytest.approx(d, abs=1e-6)
    assert r0 <= i < r0 + rows // 5 and c0 <= j < c0 + cols // 5
    assert seed_pixel(img, cell, 0.0, VisualConfig()) is None  # vacant: no pixel


# ---------------------------------------------------------------- the CLI on a real recording
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def recording(small_recording):
    return small_recording


def _explain(*args):
    return subprocess.run([sys.executable, "-m", "xuav_jax.explain", *args], capture_output=True, text=True, cwd=ROOT)


@pytest.mark.slow
def test_cli_explains_a_window_and_writes_its_files(recording, tmp_path):
    r = _explain("--recording", str(recording), "--episode", "1", "--window", "3", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert any(line.startswith("Velocity Action : ") for line in lines)
    assert any(line.startswith("Yaw Rate Action : ") for line in lines)
    payload = json.loads((tmp_path / "explanation.json").read_text())
    assert payload["window"] == [3, 7] and len(payload["attributions"]["Velocity"]) == 29
    for name in ("visual.png", "visual_raw.png", "gradients.png"):
        assert (tmp_path / name).stat().st_size > 1000


@pytest.mark.slow
def test_recording_flown_by_other_weights_is_refused(recording, tmp_path):
    """Explaining flights with weights that did not fly them would explain actions never taken."""
    with np.load(recording) as z:
        rec = {k: z[k] for k in z.files}
    assert len(str(rec["checkpoint_sha256"])) == 64  # eval names the weights it flew
    rec["checkpoint_sha256"] = np.array("0" * 64)
    stale = tmp_path / "episodes.npz"
    np.savez_compressed(stale, **rec)
    r = _explain("--recording", str(stale), "--episode", "0", "--window", "0", "--no-plots")
    assert r.returncode == 2 and "was not flown by the weights" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_cli_method_and_reference_are_recorded(recording, tmp_path):
    r = _explain("--recording", str(recording), "--episode", "1", "--window", "3", "--out", str(tmp_path),
                 "--method", "occlusion", "--reference", "vacant", "--no-plots")
    assert r.returncode == 0, r.stderr
    assert "occlusion attribution" in r.stdout
    payload = json.loads((tmp_path / "explanation.json").read_text())
    assert payload["method"] == "occlusion" and payload["units"] == "action"
    assert all(payload["reference"][name] == 0.0 for name in features.DEPTH_FEATURES)
    r = _explain("--recording", str(recording), "--episode", "1", "--window", "3", "--out", str(tmp_path),
                 "--method", "integrated_gradients", "--reference", ",".join(["0"] * 29), "--no-plots")
    assert r.returncode == 0, r.stderr


@pytest.mark.slow
def test_cli_steady_window_is_explained_and_names_the_nearest_paper_windows(recording, tmp_path):
    from xuav_jax.explain import distinguishable_windows, nearest_windows, steady_windows

    with np.load(recording) as z:
        act = z["action"][:int(z["length"][0]), 0]
    moving = distinguishable_windows(act)
    steady = next(w for w in steady_windows(act) if w not in moving)
    r = _explain("--recording", str(recording), "--episode", "0", "--window", str(steady), "--no-plots",
                 "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "Action : Held Due to : " in r.stdout, r.stdout
    near = nearest_windows(moving, steady)
    assert near and f"no Fig. 2 class in steps {steady}-{steady + 4} (the flight is steady there" in r.stdout
    assert "nearest windows the paper explains: " + " and ".join(f"--window {w} (steps {w}-{w + 4})" for w in near) in r.stdout
    payload = json.loads((tmp_path / "explanation.json").read_text())
    assert payload["nearest_distinguishable_windows"] == near and payload["steady"] and not payload["paper_window"]
    assert "Held" in payload["classes"].values()


@pytest.mark.slow
def test_cli_without_a_window_prints_every_window_and_marks_the_papers(recording, tmp_path):
    from xuav_jax.explain import distinguishable_windows

    with np.load(recording) as z:
        n = int(z["length"][1])
        act = z["action"][:n, 1]
    r = _explain("--recording", str(recording), "--episode", "1", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    rows = [line for line in r.stdout.splitlines() if line[:1] in ("*", " ") and "-" in line[2:11]
            and line[2:11].strip()[:1].isdigit()]
    assert len(rows) == n - 4
    marked = [int(line[1:].split("-")[0]) for line in rows if line.startswith("*")]
    assert marked == distinguishable_windows(act)
    payload = json.loads((tmp_path / "windows.json").read_text())
    assert [w["window"][0] for w in payload["windows"]] == list(range(n - 4))
    assert [w["window"][0] for w in payload["windows"] if w["paper_window"]] == marked
    assert any(w["steady"] for w in payload["windows"]), "a flight of the shipped policy holds its course somewhere"


def test_nearest_windows():
    from xuav_jax.explain import nearest_windows

    assert nearest_windows([3, 10, 40], 12) == [10, 40]
    assert nearest_windows([3, 10], 12) == [10]
    assert nearest_windows([], 12) == []
