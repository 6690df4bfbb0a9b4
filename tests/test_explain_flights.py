"""Explaining without a recording flies only the episodes asked for: the same flights, bit for bit,
as the whole evaluation of the same seed, and the same explanation."""

import json

import numpy as np
import pytest

from xuav_jax.explain import sources
from xuav_jax.flight import recording
from xuav_jax.flight.policy import default_policy, digest
from xuav_jax.flight.table import fly_episodes

pytestmark = pytest.mark.end_to_end  # flies episodes of the shipped policy


@pytest.fixture(scope="module")
def whole(small_recording):
    return recording.read(small_recording)


def _same_flights(whole: dict, alone: dict, which: list[int]) -> None:
    for j, k in enumerate(which):
        n = int(whole["length"][k])
        assert int(alone["length"][j]) == n and int(alone["outcome"][j]) == int(whole["outcome"][k])
        for name, steps in (("obs", n), ("action", n), ("xy", n + 1), ("yaw", n + 1)):
            np.testing.assert_array_equal(alone[name][:steps, j], whole[name][:steps, k], err_msg=f"episode {k} {name}")
        np.testing.assert_array_equal(alone["goal"][j], whole["goal"][k])


def test_an_episode_flown_alone_is_the_evaluations_flight_bit_for_bit(whole, suburban_env):
    for which in ([2], [3, 1]):
        alone = fly_episodes(suburban_env.config, which, 4, 0, None, suburban_env)
        _same_flights(whole, alone, which)
        assert list(alone["episodes"]) == which and str(alone["checkpoint_sha256"]) == str(whole["checkpoint_sha256"])


def test_explain_flies_alone_when_the_mean_is_on_record(whole, suburban_env, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no runs/eval recording here
    config = suburban_env.config
    mean = recording.recording_mean(whole["obs"], whole["length"])
    row = {"policy": "sac", "scene": "suburban", "scene_seed": None, "seed": 0, "episodes": 4,
           "checkpoint_sha256": digest(default_policy()), "observation_mean": [float(v) for v in mean]}
    said = []
    # no record: the mean needs the whole evaluation, which would be flown again
    assert sources.recorded_mean(config, str(default_policy()), 4, 0) is None
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "table.json").write_text(json.dumps({"rows": [row]}))
    assert sources.recorded_mean(config, str(default_policy()), 4, 0) == row["observation_mean"]
    assert sources.recorded_mean(config, str(default_policy()), 5, 0) is None  # another evaluation
    rec, path, checkpoint, index = sources.episodes_for(config, [2], episodes=4, seed=0, notify=said.append,
                                                        env=lambda: suburban_env)
    assert index == [0] and "flying episode 2 of the evaluation (4 episodes, seed 0) alone" in said[0]
    assert not (tmp_path / "runs").exists()  # nothing written
    _same_flights(whole, rec, [2])
    np.testing.assert_array_equal(sources.parse_reference("mean", rec), sources.parse_reference("mean", whole))
    np.testing.assert_array_equal(sources.parse_reference("vacant", rec), sources.parse_reference("vacant", whole))
    with pytest.raises(sources.UsageError, match="episode 4 is not in the evaluation of 4 episodes"):
        sources.episodes_for(config, [4], episodes=4, seed=0, env=lambda: suburban_env)
