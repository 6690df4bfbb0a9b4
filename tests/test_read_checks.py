"""Every value is checked where the library reads it (issue 42 items 5 and 10): the env config
(``make_env``, before any scene is built), an earlier output ``release runs`` reads back, and the
temporary files a killed write of a figure leaves.  The command lines' rows are in
tests/test_bad_input.py; the Gymnasium env's in tests/test_gymnasium.py."""

import json
from pathlib import Path

import pytest

from xuav_jax import tree
from xuav_jax.sim.env import EnvConfig, make_env

BAD_CONFIGS = [
    ("scene_seed", 2**40, "scene_seed must be in [0, 4294967295] or None"),
    ("scene_seed", -1, "scene_seed must be in [0, 4294967295] or None"),
    ("wind.mean_speed", 1e30, "wind.mean_speed + speed_spread must be <= 30 m/s"),
    ("wind.speed_spread", 31.0, "wind.mean_speed + speed_spread must be <= 30 m/s"),
    ("wind.gust_intensity", 1e30, "wind.gust_intensity must be in [0, 30] (m/s)"),
    ("wind.direction_deg", 1e30, "wind.direction_deg must be in [-360, 360] or None"),
    ("wind.gust_time_constant", 0.05, "wind.gust_time_constant must be >= the control step (0.1 s = substeps x 0.025 s)"),
]


@pytest.mark.parametrize("path, value, message", BAD_CONFIGS, ids=[f"{p}={v}" for p, v, _ in BAD_CONFIGS])
def test_make_env_refuses_a_value_out_of_range_before_any_build(path, value, message, monkeypatch):
    """``make_env`` (every env's front door: commands, Gymnasium, Brax) checks the config itself."""
    import xuav_jax.sim.env as env_module

    monkeypatch.setattr(env_module, "load_model", lambda *a, **k: pytest.fail("a scene was built"))
    with pytest.raises(tree.ConfigError) as e:
        make_env(tree.replace(EnvConfig(), path, value))
    assert message in str(e.value) and "\n" not in str(e.value)


def test_the_bounds_keep_what_runs_use():
    """The largest seed, a storm of wind and a gust time constant of one control step still pass."""
    for path, value in (("scene_seed", 2**32 - 1), ("wind.mean_speed", 30.0), ("wind.gust_intensity", 30.0),
                        ("wind.gust_time_constant", 0.1), ("wind.direction_deg", -360.0)):
        tree.validate(tree.replace(EnvConfig(), path, value))
    tree.validate(tree.replace(EnvConfig(), "substeps", 80))  # a 2 s control step: the default 2 s gusts still fit


def _row(scene, scene_seed, rate=0.5):
    return {"scene": scene, "scene_seed": scene_seed, "per_seed": [{"success_rate": rate, "counts": {"success": 1}}]}


@pytest.fixture
def scored(monkeypatch, tmp_path):
    """``release runs``' scoring with one fake run and no flight: returns the rows it was told were done."""
    from xuav_jax.config import Config
    from xuav_jax.release import runs

    given = []
    run = {"dir": tmp_path / "run", "seed": 0, "config": {"train": {"total_env_steps": 10}},
           "result": {"wall_clock_s": 1.0, "config": {"train": {"total_env_steps": 10}}}}
    monkeypatch.setattr(runs, "read_runs", lambda dirs: [run])
    monkeypatch.setattr(runs, "trained_config", lambda r: Config())
    monkeypatch.setattr(runs, "digest", lambda path: "d" * 64)
    monkeypatch.setattr(runs, "stacked_policies", lambda paths, trained: None)
    monkeypatch.setattr(runs, "plot", lambda result, path: None)
    monkeypatch.setattr(runs, "markdown", lambda result, training: "")

    def score_rows(trained, params, episodes, rows, done, on_row=None):
        given.append(dict(done))
        return {**done, ("urban", None): _row("urban", None)}

    monkeypatch.setattr(runs, "score_rows", score_rows)

    def score(out: Path, lines: list):
        runs.score_runs([run["dir"]], 2, out, "python -m xuav_jax.release runs run", log=lines.append)
        return given[-1]
    return score


def _earlier(**changes) -> dict:
    from xuav_jax.release.runs import FORMAT

    return {"format": FORMAT, "policy_sha256": ["d" * 64], "episodes": 2,
            "row_results": [_row("suburban", None, 0.75)], **changes}


DAMAGED = {
    "cut": json.dumps(_earlier())[:50],
    "a list": "[1, 2]",
    "a row without its results": json.dumps(_earlier(row_results=[{"scene": "suburban", "scene_seed": None}])),
    "a row of another seed count": json.dumps(_earlier(row_results=[{**_row("suburban", None), "per_seed": []}])),
    "a row of scene mars": json.dumps(_earlier(row_results=[_row("mars", None)])),
    "not a number": json.dumps(_earlier(row_results=[_row("suburban", None, "high")])),
    "another format": json.dumps(_earlier(format="something/2")),
}


@pytest.mark.parametrize("text", DAMAGED.values(), ids=DAMAGED.keys())
def test_release_runs_over_its_own_damaged_output_keeps_it_aside_and_scores_again(text, scored, tmp_path):
    """An earlier ``<out>.json`` that is not whole: kept as it was, one line says so, every row flown again."""
    out = tmp_path / "out" / "make_train_seeds"
    out.parent.mkdir()
    out.with_suffix(".json").write_text(text)
    lines = []
    assert scored(out, lines) == {}, "a damaged earlier output's rows were kept"
    assert len(lines) == 1 and "is not the whole output of release runs (kept as make_train_seeds.json.damaged-1)" in lines[0]
    assert (out.parent / "make_train_seeds.json.damaged-1").read_text() == text
    assert json.loads(out.with_suffix(".json").read_text())["complete"] is False  # the new output, whole


def test_release_runs_keeps_the_rows_of_its_whole_earlier_output(scored, tmp_path):
    out = tmp_path / "make_train_seeds"
    out.with_suffix(".json").write_text(json.dumps(_earlier()))
    lines = []
    assert scored(out, lines) == {("suburban", None): _row("suburban", None, 0.75)} and lines == []
    out.with_suffix(".json").write_text(json.dumps(_earlier(episodes=3)))  # other episodes: nothing kept, nothing damaged
    assert scored(out, lines) == {} and lines == [] and not list(tmp_path.glob("*.damaged-*"))


def test_explain_removes_what_a_killed_write_of_its_figures_left(small_recording, tmp_path, capsys):
    """``.visual.png.*.tmp`` (a killed explain's figure) goes on the next start, as the JSON's temp does."""
    from xuav_jax.explain.__main__ import PNGS, main

    out = tmp_path / "window"
    out.mkdir()
    for name in ("explanation.json", *PNGS):
        (out / f".{name}.abc123.tmp").write_bytes(b"half a file")
    (out / "notes.tmp").write_text("not ours")
    assert main(["--recording", str(small_recording), "--window", "0", "--no-plots", "--out", str(out)]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == ["explanation.json", "notes.tmp"]
