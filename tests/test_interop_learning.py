"""``experiments.interop_trainers`` (issue 41 item 2): SB3's SAC and skrl's SAC, each for a
wall-clock budget, scored on the committed scene by our evaluator along the way; at a toy size.
Neither trainer is a dependency: without them only the command-line checks run here."""

from __future__ import annotations

import json

import pytest

from experiments import interop_trainers

pytestmark = [pytest.mark.slow, pytest.mark.end_to_end]  # a research script (experiments/ stays out of the fast set)


@pytest.mark.parametrize("argv", [["--trainers", "sb3_sac,ppo"], ["--budget-s", "0"], ["--eval-episodes", "0"]])
def test_a_bad_option_is_one_line_and_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as e:
        interop_trainers.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err


def test_each_trainer_trains_for_its_budget_and_is_scored_along_the_way(tmp_path):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("skrl")
    out = tmp_path / "it.json"
    argv = ["--smoke", "--budget-s", "30", "--eval-every-s", "10", "--eval-episodes", "2", "--episodes", "3",
            "--out", str(out)]
    assert interop_trainers.main(argv + ["--trainers", "sb3_sac"]) == 0
    assert interop_trainers.main(argv + ["--trainers", "skrl_sac"]) == 0  # merged into the same file
    result = json.loads(out.read_text())
    assert result["smoke"] and list(result["results"]) == list(interop_trainers.TRAINERS)
    assert 0 <= result["straight_baseline"]["success_rate"] <= 1  # results/table.json's fly-straight row
    for name, entry in result["results"].items():
        assert entry["complete"] and entry["train_wall_clock_s"] >= 30 and entry["env_steps"] > 0, name
        assert entry["curve"] and all(p["episodes"] == 2 and 0 <= p["success_rate"] <= 1 for p in entry["curve"])
        final = entry["final"]
        assert final["episodes"] == 3 and sum(final["counts"].values()) == 3 and final["env_steps"] == entry["env_steps"]
        assert entry["machine"]["cpu_model"] is not None and entry["versions"]["torch" if name == "sb3_sac" else "skrl"]
    assert out.with_suffix(".png").stat().st_size > 1000
