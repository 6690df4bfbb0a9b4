"""``experiments.brax_vs_ours`` runs end to end (issue 26 item 2): Brax PPO, Brax SAC and ours, one
after another in one process, each stopped by the wall-clock budget, each final policy scored on
the committed scene by our evaluator; at a toy size (``--smoke``, a short env, a tiny preset)."""

from __future__ import annotations

import json
import math

import pytest

from experiments import brax_vs_ours

pytestmark = [pytest.mark.slow, pytest.mark.end_to_end]  # a research script at a tiny size (experiments/ stays out of the fast set)

TINY_OURS = [  # 80 env steps per call, an evaluation every 160
    "env.max_steps=20", "env.layouts=1", "train.num_envs=8", "train.iterations_per_call=10", "train.updates_per_iteration=1",
    "train.replay_capacity=2000", "train.learning_starts=64", "sac.batch_size=32", "sac.actor_hidden=16,16",
    "sac.critic_hidden=16,16", "train.checkpoint_every_s=1000", "train.eval_episodes=0", "train.eval_every_steps=160",
    "train.eval_during_episodes=5", "train.select_scene_seeds=4", "train.total_env_steps=100000",
]


def test_brax_vs_ours_runs_each_learner_for_the_budget(tmp_path, capsys):
    """Three trainers compile and train in-process."""
    out = tmp_path / "bvo.json"
    argv = ["--smoke", "--budget-s", "3", "--episodes", "4", "--ppo-resets-per-eval", "1", "--sac-eval-every", "64",
            "--runs-dir", str(tmp_path / "runs"), "--out", str(out)]
    for item in TINY_OURS:
        argv += ["--set", item]
    assert brax_vs_ours.main(argv) == 0
    result = json.loads(out.read_text())
    assert result["complete"] and result["smoke"] and list(result["results"]) == list(brax_vs_ours.LEARNERS)
    assert result["machine"]["cpu_model"] is not None and len(result["load_average_start"]) == 3
    for name, r in result["results"].items():
        curve = r["curve"]
        assert curve and all(0.0 <= p["success_rate"] <= 1.0 for p in curve), name
        assert 0.0 <= r["final_committed_success_rate"] <= 1.0 and isinstance(r["learned"], bool)
        assert r["wall_clock_s"] >= 3 or name == "ours" and r["env_steps"] >= 100000, (name, r["wall_clock_s"])
        if name != "ours":  # the budget, not the step count, stopped Brax; it trained before it stopped
            assert r["stopped_by"] == "budget" and len(curve) >= 2 and curve[-1]["env_steps"] > 0
            assert all(0.0 <= p["committed_success_rate"] <= 1.0 for p in curve)
            assert all(math.isfinite(p["mean_return"]) for p in curve), "Brax's evaluation return (finite parameters)"
    assert set(result["did_not_learn"]) <= set(brax_vs_ours.LEARNERS)
    assert out.with_suffix(".png").stat().st_size > 1000
    assert "did not learn" in capsys.readouterr().out


def test_bad_learner_is_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        brax_vs_ours.main(["--learners", "brax_ppo,dqn"])
    assert e.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1
