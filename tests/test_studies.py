"""The wind-recipe and grid-ablation studies' bookkeeping: the bar, the parsing, the tables (no training)."""

import argparse

import pytest

from experiments import grid_ablation, wind_recipe
from xuav_jax.scenes.splits import TABLE_ROWS

pytestmark = [pytest.mark.slow, pytest.mark.end_to_end]  # research scripts' bookkeeping (experiments/ stays out of the fast set)


def _rows(calm, wind, shipped_calm=1.0, shipped_wind=1.0):
    return [{"scene": s, "scene_seed": k, "calm": {"seeds": list(calm), "shipped": shipped_calm},
             "wind": {"seeds": list(wind), "shipped": shipped_wind}} for s, k in TABLE_ROWS]


def test_wind_bar_is_one_calm_point_and_95_in_the_wind_on_every_row_and_seed():
    assert wind_recipe.verdict(_rows([0.99, 1.0], [0.95, 0.97]), [0, 1])["holds"]
    assert not wind_recipe.verdict(_rows([0.98, 1.0], [0.95, 0.97]), [0, 1])["holds"]  # 2 points below the shipped 100
    assert not wind_recipe.verdict(_rows([0.99, 1.0], [0.94, 0.99]), [0, 1])["holds"]  # one seed under 95 in the wind
    assert wind_recipe.verdict(_rows([0.98], [0.96], shipped_calm=0.99), [0])["holds"]  # within 1 of a shipped 99
    partial = _rows([1.0], [1.0])[:3]
    assert not wind_recipe.verdict(partial, [0])["holds"]  # rows not measured yet do not pass
    result = {"run_dir": "runs/x", "seeds": [0, 1], "episodes": 100, "wind": 6.0, "gust_ratio": 0.2, "device": "cpu: cpu",
              "verdict": wind_recipe.verdict(_rows([0.98, 1.0], [0.95, 0.97]), [0, 1])}
    md = wind_recipe.markdown(result)
    assert md.count("MISS") == len(TABLE_ROWS) and "**no**" in md


def test_grid_sizes_parse_and_bad_ones_are_one_line():
    assert grid_ablation._grids("3,5,7,9") == [(3, 3), (5, 5), (7, 7), (9, 9)]
    assert grid_ablation._grids("3x7, 5") == [(3, 7), (5, 5)]
    for bad in ("", "0", "3,3", "a", "3x", "-1"):
        with pytest.raises(argparse.ArgumentTypeError, match="--grids"):
            grid_ablation._grids(bad)


def test_grid_table_reports_min_and_median_per_row_and_what_was_measured():
    summary = [{"scene": s, "scene_seed": k, "min": 0.9, "median": 0.96} for s, k in TABLE_ROWS]
    grid = {"grid": "3x3", "inputs": 13, "train": {"env_steps": 120000, "complete": True, "summary": summary, "seeds": []},
            "bench": {"env_steps_per_s": 8431.0, "envs": 1024},
            "trust": [{"deletion_ratio_k3": 2.2, "jaccard_1pct": 0.99, "identical_text_1pct": 0.95, "ms_per_window": 0.3}]}
    untimed = {"grid": "5x5", "inputs": 29, "train": {"env_steps": 60000, "complete": False, "summary": summary[:2], "seeds": []}}
    md = grid_ablation.markdown({"preset": "cpu", "overrides": ["train.total_env_steps=120000"], "seeds": [0, 1, 2],
                                 "episodes": 100, "device": "cpu: cpu", "grids": [grid, untimed]})
    assert "| 3x3 | 13 | 120,000 | 90 / 96 |" in md and "| 0/8 |" in md
    assert "60,000 (capped)" in md and "| 5x5 | - |" in md
    assert "8,431 at 1,024 envs" in md and "2.20 (2.20)" in md
