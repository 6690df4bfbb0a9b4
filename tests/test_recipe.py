"""``python -m xuav_jax.release seeds``: a recipe over seeds in one program, its table, its resume."""

import argparse
import json

import pytest

from xuav_jax.release import __main__ as release
from xuav_jax import cli


def test_seed_lists():
    assert cli.seed_list("0-3") == [0, 1, 2, 3] and cli.seed_list("5,1,9") == [5, 1, 9]
    for bad in ("", "0,0", "3-1", "-1", "0-99999999999", "x", "4294967296"):
        with pytest.raises(argparse.ArgumentTypeError, match="--seeds must be distinct integers"):
            cli.seed_list(bad)


@pytest.mark.slow
@pytest.mark.end_to_end
def test_seeds_command_trains_scores_and_resumes(tmp_path, capsys):
    """Two seeds of the cpu recipe for a few hundred steps: one program, a row per seed on each
    committed scene, the JSON shape the README's table reads; run again, it trains nothing more
    and keeps the rows."""
    out = tmp_path / "table"
    argv = ["seeds", "--seeds", "0,1", "--episodes", "3", "--rows", "committed", "--runs-dir", str(tmp_path / "runs"),
            "--name", "two", "--out", str(out), "--set", "train.total_env_steps=320", "train.learning_starts=160",
            "train.eval_every_steps=160", "train.iterations_per_call=10", "train.eval_during_episodes=5", "train.eval_episodes=0",
            "env.layouts=1", "train.select_scene_seeds=4", "train.replay_capacity=2048"]  # one validation layout, not five
    assert release.main(argv) == 0
    result = json.loads(out.with_suffix(".json").read_text())
    assert [s["seed"] for s in result["seeds"]] == [0, 1] and result["env_steps"] >= 320
    for s in result["seeds"]:
        assert [(r["scene"], r["scene_seed"]) for r in s["rows"]] == [("suburban", None), ("urban", None)]
        assert all(0.0 <= r["success_rate"] <= 1.0 and sum(r["counts"].values()) == 3 for r in s["rows"])
        assert len(s["validation_curve"]["env_steps"]) == 2
    assert [r["seeds"] for r in result["summary"]] == [2, 2]
    assert out.with_suffix(".md").is_file() and out.with_suffix(".png").stat().st_size > 0
    for s in (0, 1):
        assert (tmp_path / "runs" / "two" / f"seed-{s}" / "policy.msgpack").is_file()
    capsys.readouterr()
    assert release.main(argv) == 0
    assert "resuming" in capsys.readouterr().out
    again = json.loads(out.with_suffix(".json").read_text())
    assert again["seeds"] == result["seeds"] and again["env_steps"] == result["env_steps"]
    # another recipe in the same folder: one line, exit 2
    assert release.main([*argv[:-1], "train.replay_capacity=4096"]) == 2
    assert "holds another run" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.end_to_end
def test_runs_command_scores_a_7x7_run_with_its_own_camera(tmp_path, capsys):
    """A run trained on a 7 x 7 grid (toy-sized, one layout) is scored by ``release runs`` on the
    committed scenes with its own camera, in the JSON shape the README reads; the default env's
    Table I refuses its policy in one line."""
    from xuav_jax import train
    from xuav_jax.release.runs import TRAINING

    run = tmp_path / "runs" / "g7"
    assert train.main(["--preset", "cpu", "--runs-dir", str(tmp_path / "runs"), "--name", "g7", "--set",
                       "env.camera.grid_rows=7", "env.camera.grid_cols=7", "env.layouts=1", "train.total_env_steps=320",
                       "train.learning_starts=160", "train.eval_every_steps=0", "train.iterations_per_call=10",
                       "train.eval_episodes=0", "train.replay_capacity=2048"]) == 0
    card = json.loads((run / "policy.json").read_text())
    assert card["contract"]["grid_rows"] == card["contract"]["grid_cols"] == 7 and card["obs_size"] == 53
    out = tmp_path / "results" / "g7"
    assert release.main(["runs", str(run), "--episodes", "2", "--rows", "committed", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"({TRAINING})" in printed and "suburban committed:" in printed
    result = json.loads(out.with_suffix(".json").read_text())
    assert result["config"]["env"]["camera"]["grid_rows"] == 7 and not result["complete"]  # two rows of eight
    (seed,) = result["seeds"]
    assert seed["seed"] == 0 and seed["cut_by_time_budget"] is None
    assert [(r["scene"], r["scene_seed"]) for r in seed["rows"]] == [("suburban", None), ("urban", None)]
    assert all(sum(r["counts"].values()) == 2 for r in seed["rows"])
    assert [r["seeds"] for r in result["summary"]] == [1, 1]
    assert TRAINING in out.with_suffix(".md").read_text() and out.with_suffix(".png").stat().st_size > 0
    assert release.main(["table", "--checkpoint", str(run / "policy.msgpack"), "--out", str(tmp_path / "t")]) == 2
    assert "was trained on a 7x7 depth grid but the environment has 5x5" in capsys.readouterr().err


def test_a_run_cut_by_a_time_budget_is_incomplete_in_the_table():
    from xuav_jax.release.recipe import markdown, summary

    note = "train.time_budget_s = 60 s stopped it at env step 1,600 of 720,000: not the recipe's run"
    seeds = [{"seed": s, "policy_env_steps": 1600, "selection_success_rate": None, "cut_by_time_budget": cut,
              "rows": [{"scene": "suburban", "scene_seed": None, "success_rate": 0.5}]} for s, cut in ((0, None), (1, note))]
    result = {"preset": "runs", "overrides": [], "seeds": seeds, "episodes": 2, "device": "cpu: cpu", "training_wall_clock_s": 9,
              "env_steps": 1600, "total_env_steps": 720_000, "complete": False, "summary": summary(seeds)}
    text = markdown(result, "one program")
    assert "(**incomplete**)" in text and "| 1 (incomplete) | 50 |" in text and "| 0 | 50 |" in text
    assert text.rstrip().endswith(f"Seed 1: {note}.")
