"""Procedural scenes: determinism, obstacle rules, the committed MJCF, and the CLI."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from xuav_jax import scenes
from xuav_jax._quiet import mujoco
from xuav_jax.scenes.layout import START_CLEAR_RADIUS, WORKSPACE_HALF
from xuav_jax.scenes.loading import scene_path

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("kind", scenes.SCENE_KINDS)
def test_same_seed_same_file(kind):
    assert scenes.scene_xml(kind, 3) == scenes.scene_xml(kind, 3)
    assert scenes.scene_xml(kind, 3) != scenes.scene_xml(kind, 4)


@pytest.mark.parametrize("kind", scenes.SCENE_KINDS)
def test_committed_scene_is_seed_zero_and_loads(kind):
    text = scene_path(kind).read_text()
    assert text == scenes.scene_xml(kind, 0), "regenerate with `make scenes`"
    model = mujoco.MjModel.from_xml_path(str(scene_path(kind)))
    assert model.nmat >= 1  # mjx.ray needs a material
    assert model.nu == 3 and model.nq == 3


def test_suburban_contents():
    layout = scenes.generate("suburban", 0)
    labels = {p.label for p in layout.primitives}
    assert {"house", "roof", "trunk", "canopy", "pole", "crossarm"} <= labels
    assert {p.kind for p in layout.primitives} <= {"box", "capsule", "sphere"}
    tops = {"tree": [], "pole": []}
    for p in layout.primitives:
        if p.label == "canopy":
            tops["tree"].append((p.pos[2] + p.size[0], p.pos[2] - p.size[0]))
        if p.label == "pole":
            tops["pole"].append(p.pos[2] + p.size[1] + p.size[0])
            assert 0.2 <= p.size[0] <= 0.3
    heights = np.array([t for t, _ in tops["tree"]])
    assert heights.min() >= 12.0 - 1e-6 and heights.max() <= 30.0 + 1e-6
    assert any(lo <= 20.0 <= hi for hi, lo in tops["tree"]), "some canopies must reach the flight level"
    poles = np.array(tops["pole"])
    assert poles.min() >= 15.0 - 1e-6 and poles.max() <= 25.0 + 1e-6


def test_urban_contents():
    layout = scenes.generate("urban", 0)
    hs = [p.pos[2] + (p.size[2] if p.kind == "box" else p.size[1] + p.size[0]) for p in layout.primitives]
    assert min(hs) >= 25.0 - 1e-6 and max(hs) <= 150.0 + 1e-6
    assert any(p.label == "tower" for p in layout.primitives)


@pytest.mark.parametrize("kind", scenes.SCENE_KINDS)
@pytest.mark.parametrize("seed", [0, 7])
def test_start_is_clear(kind, seed):
    from reference import surface_distance

    from xuav_jax.scenes.loading import load_model
    from xuav_jax.sim import depth

    obstacles = depth.obstacle_arrays(load_model(kind, seed))
    assert surface_distance(obstacles, (0.0, 0.0, 20.0)) > START_CLEAR_RADIUS - 1e-6


def test_goals_obey_the_rules(suburban_env, urban_env):
    for env in (suburban_env, urban_env):
        from reference import surface_distance

        b = np.asarray(env.starts.goal_bearings[0, : int(env.starts.goal_counts[0])])
        assert len(b) > 100
        for bearing in b[:: max(1, len(b) // 60)]:
            g = (120 * math.cos(bearing), 120 * math.sin(bearing), 20.0)
            assert max(abs(g[0]), abs(g[1])) < WORKSPACE_HALF
            assert surface_distance(env.obstacles, g) >= 3.0


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "xuav_jax.scenes", *args], capture_output=True, text=True, cwd=ROOT)


@pytest.mark.slow
def test_cli_writes_deterministic_file(tmp_path):
    out = tmp_path / "s.xml"
    r = _cli("--kind", "urban", "--seed", "5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert out.read_text() == scenes.scene_xml("urban", 5)
    assert "Failed to import" not in r.stdout + r.stderr


@pytest.mark.slow
def test_check_reports_a_scene_and_rejects_malformed_mjcf(tmp_path):
    ok = _cli("--check", str(scene_path("urban")))
    assert ok.returncode == 0 and "goal bearings" in ok.stdout
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><geom type='box'/></mujoco>")
    r = _cli("--check", str(bad))
    assert r.returncode == 2 and "malformed MJCF" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
