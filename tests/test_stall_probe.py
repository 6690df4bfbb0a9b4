"""experiments.stall_probe: a timed-out flight's last action, with parts of the observation changed."""

import jax.numpy as jnp
import numpy as np
import pytest

from experiments import stall_probe
from xuav_jax.flight.policy import default_policy
from xuav_jax.flight.policy import load as load_policy_fn
from xuav_jax.sim import features
from xuav_jax.sim.env import SUCCESS, TIME_LIMIT

pytestmark = [pytest.mark.slow, pytest.mark.end_to_end]  # a research script end to end at a tiny size (experiments/ stays out of the fast set)


def test_stall_probe_reports_each_timeout_with_its_counterfactual_actions(tmp_path, capsys):
    steps, eps = 6, 3
    rng = np.random.default_rng(0)
    obs = rng.uniform(0.0, 1.0, (steps, eps, features.NUM_FEATURES)).astype(np.float32)
    rec = {
        "xy": np.zeros((steps + 1, eps, 2), np.float32), "obs": obs, "goal": np.full((eps, 2), 3.0, np.float32),
        "outcome": np.array([TIME_LIMIT, SUCCESS, TIME_LIMIT], np.int32), "length": np.array([6, 2, 4], np.int32),
        "checkpoint": np.array(str(default_policy())),
    }
    path = tmp_path / "episodes.npz"
    np.savez(path, **rec)
    rows = stall_probe.probe(path, [str(default_policy())])
    assert [r["episode"] for r in rows] == [0, 2], "only the time-limited episodes"
    fn, _ = load_policy_fn("sac", str(default_policy()))
    last = obs[3, 2]  # episode 2 ended at step index length - 1 = 3
    acts = rows[1]["actions"][str(default_policy())]
    np.testing.assert_allclose(acts["base"], np.asarray(fn(jnp.asarray(last))), atol=0.006)  # rounded to 0.01
    vacant = last.copy()
    vacant[:15] = 0.0
    np.testing.assert_allclose(acts["upper_rows_vacant"], np.asarray(fn(jnp.asarray(vacant))), atol=0.006)
    assert abs(rows[1]["depth_grid"][0][0] - float(last[0])) < 0.006
    assert stall_probe.main([str(path), "--json", str(tmp_path / "s.json")]) == 0  # the recording's own policy
    assert "2 time-limited episodes" in capsys.readouterr().out
    assert stall_probe.main([str(tmp_path / "missing.npz")]) == 2
    assert stall_probe.main([str(path), "--policies", str(tmp_path / "nope.msgpack")]) == 2
