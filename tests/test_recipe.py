"""``python -m xuav_jax.release seeds``: a recipe over seeds in one program, its table, its resume."""

import argparse
import json

import pytest

from xuav_jax import release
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
            "train.eval_every_steps=160", "train.iterations_per_call=10", "train.eval_during_episodes=3", "train.eval_episodes=0", "train.replay_capacity=2048"]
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
