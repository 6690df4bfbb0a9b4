"""experiments.crash_report: what a crashed episode of a recording hit, from where, how fast."""

import math

import numpy as np
import pytest
from reference import surface_distance

from experiments import crash_report
from xuav_jax.sim import depth, features
from xuav_jax.sim.env import CRASH, SUCCESS

pytestmark = [pytest.mark.slow, pytest.mark.end_to_end]  # a research script end to end at a tiny size (experiments/ stays out of the fast set)


def _recording(tmp_path, xy, yaw, speed_feature):
    steps, eps = 12, 2
    rec = {
        "xy": np.zeros((steps + 1, eps, 2), np.float32), "yaw": np.zeros((steps + 1, eps), np.float32),
        "obs": np.zeros((steps, eps, features.NUM_FEATURES), np.float32),
        "action": np.zeros((steps, eps, 2), np.float32), "goal": np.full((eps, 2), 50.0, np.float32),
        "outcome": np.array([CRASH, SUCCESS], np.int32), "length": np.array([10, 12], np.int32),
        "scene": np.array("suburban"), "scene_seed": np.array(-1),
    }
    rec["xy"][9, 0], rec["yaw"][9, 0] = xy, yaw  # the step before the crash (index length - 1)
    rec["obs"][9, 0, features.FEATURE_NAMES.index("Velocity")] = speed_feature
    rec["obs"][5, 0, 3] = 0.9  # a close obstacle seen in the last 10 steps
    path = tmp_path / "episodes.npz"
    np.savez(path, **rec)
    return path


def test_crash_report_names_the_obstacle_its_bearing_and_distance(tmp_path, suburban_env):
    arrays = suburban_env.obstacles
    # A point at flight level 1.5 m from a tree canopy (a sphere), facing the canopy's centre.
    spheres = arrays["sphere"]
    for i in range(len(spheres["pos"])):
        centre, radius = spheres["pos"][i], spheres["size"][i, 0]
        dz = 20.0 - centre[2]
        if abs(dz) >= radius:
            continue  # the canopy does not reach flight level
        p = np.array([centre[0] + math.sqrt((radius + 1.5) ** 2 - dz**2), centre[1], 20.0])
        truth = surface_distance(arrays, p)
        if truth == pytest.approx(1.5, abs=1e-3):  # nothing nearer than this canopy
            break
    else:
        pytest.fail("no canopy at flight level with 1.5 m of clear space beside it")
    yaw = math.atan2(centre[1] - p[1], centre[0] - p[0])
    rows = crash_report.crashes(_recording(tmp_path, p[:2], yaw, 0.5), env=suburban_env)
    assert [r["episode"] for r in rows] == [0]  # the successful episode is not listed
    r = rows[0]
    assert r["surface_distance_m"] == pytest.approx(truth, abs=0.01)
    assert r["speed_m_s"] == pytest.approx(0.5 * features.V_MAX, abs=0.01)
    assert r["max_depth_feature_last10"] == pytest.approx(0.9)
    assert r["obstacle"] == "sphere" and abs(r["bearing_deg"]) < 0.5  # straight ahead


def test_crash_report_bad_input_exits_2(tmp_path, capsys):
    assert crash_report.main([str(tmp_path / "missing.npz")]) == 2
    (tmp_path / "junk.npz").write_bytes(b"not a recording")
    assert crash_report.main([str(tmp_path / "junk.npz")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("error: ") for line in err)
