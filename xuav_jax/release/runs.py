"""``release runs``: a recipe as the distribution users get, from the runs ``make train --seed s`` made.

:func:`score_runs` reads finished run folders of one recipe (the same config but for
``train.seed`` and what a resume may change), flies each run's ``policy.msgpack`` on the rows
of Table I (:func:`xuav_jax.release.recipe.score_rows`: the env the runs trained in, with its
camera and grid, each row's scene and layout), all seeds in one rollout per row, and writes
``<out>.json`` / ``.md`` / ``.png`` in the shape of :mod:`xuav_jax.release.seeds` (per seed,
then min / median / mean per row), with each run's training wall clock, FLOPs, policy digest
and ``cut_by_time_budget`` (a run a user's ``--time-budget-s`` cut: the table is incomplete).
Rows already scored for the same policies are kept when it runs again; an earlier ``<out>.json``
that is not whole (cut, edited, of another format) is kept aside as ``<out>.json.damaged-<n>``,
said in one line, and every row is scored again (:func:`earlier_rows`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

from xuav_jax import config as cfg
from xuav_jax.errors import UserError
from xuav_jax.files import atomic_write_bytes, portable
from xuav_jax.flight.policy import digest
from xuav_jax.release.recipe import markdown, plot, pooled, row_line, score_rows, seed_rows, shipped_score, stacked_policies, summary
from xuav_jax.sac.run import RESUMABLE
from xuav_jax.sac.run_logs import keep_aside
from xuav_jax.scenes.layout import SCENE_KINDS
from xuav_jax.scenes.splits import TABLE_ROWS
from xuav_jax.tree import ConfigError

FORMAT = "xuav_jax.recipe_runs/1"
TRAINING = "summed over the runs, each its own process"
"""how the runs' training time was spent, for :func:`xuav_jax.release.recipe.markdown`"""


class RunsError(UserError):
    """The run folders given are not finished runs of one recipe."""


def read_runs(run_dirs: list[Path]) -> list[dict]:
    """Each run's ``result.json`` with its folder; ``RunsError`` unless finished runs of one recipe, distinct seeds."""
    runs = []
    for d in run_dirs:
        path = Path(d) / "result.json"
        if not path.is_file() or not (Path(d) / "policy.msgpack").is_file():
            raise RunsError(f"{d} holds no finished run (result.json and policy.msgpack): train it with python -m xuav_jax.train")
        try:
            result = json.loads(path.read_text())
            config = dict(result["config"])
            seed = int(result["seed"])
        except (OSError, ValueError, KeyError, TypeError):
            raise RunsError(f"{path} is not the result of a training run") from None
        runs.append({"dir": Path(d), "result": result, "seed": seed, "config": config})
    recipe = [_without_seed(r["config"]) for r in runs]
    if any(c != recipe[0] for c in recipe):
        odd = next(r["dir"] for r, c in zip(runs, recipe) if c != recipe[0])
        raise RunsError(f"{odd} was trained with another recipe than {runs[0]['dir']} (their configs differ beyond train.seed)")
    seeds = [r["seed"] for r in runs]
    if len(set(seeds)) != len(seeds):
        raise RunsError(f"two runs have the same seed ({seeds}): give each seed once")
    return runs


def _without_seed(config: dict) -> dict:
    """``config`` less ``train.seed`` and what a resume may change (:data:`xuav_jax.sac.run.RESUMABLE`)."""
    drop = {"seed"} | {path.split(".", 1)[1] for path in RESUMABLE if path.startswith("train.")}
    return {**config, "train": {k: v for k, v in config.get("train", {}).items() if k not in drop}}


def trained_config(run: dict) -> cfg.Config:
    """The config tree run ``run`` (of :func:`read_runs`) was trained with; ``RunsError`` if this version cannot read it."""
    try:
        return cfg.from_dict(run["config"])
    except (ConfigError, TypeError) as e:
        raise RunsError(f"{run['dir'] / 'result.json'} has a config this version cannot read ({e})") from None


def score_runs(run_dirs: list[Path], episodes: int, out: Path, command: str, rows=TABLE_ROWS,
               log: Callable[[str], None] = lambda line: None) -> dict:
    """Fly every run's policy on ``rows`` (``episodes`` each, eval's episodes) in the env the runs
    trained in; write ``out``.*; return the result."""
    runs = read_runs(run_dirs)
    trained = trained_config(runs[0]).env  # one recipe: the same env for every run
    t0 = time.perf_counter()
    digests = [digest(r["dir"] / "policy.msgpack") for r in runs]
    done = earlier_rows(out.with_suffix(".json"), digests, episodes, log)  # before the policies load and fly
    params = stacked_policies([r["dir"] / "policy" for r in runs], trained)

    def scored(row: dict, done: dict) -> None:
        log(row_line(row))
        _write(out, runs, digests, episodes, command, done, t0, final=False)

    done = score_rows(trained, params, episodes, rows, done, on_row=scored)
    return _write(out, runs, digests, episodes, command, done, t0, final=True)


def earlier_rows(path: Path, digests: list[str], episodes: int, log: Callable[[str], None] = lambda line: None) -> dict:
    """The rows an earlier ``release runs`` wrote to ``path`` (its ``.json``) for these policies
    (``digests``) and ``episodes``: ``(scene, scene_seed) -> row``, as :func:`score_rows` keeps them;
    ``{}`` for none or other policies.  A file that is not whole is kept aside
    (``<name>.damaged-<n>``, :func:`xuav_jax.sac.run_logs.keep_aside`) and ``log`` hears one line."""
    if not path.is_file():
        return {}
    data = path.read_bytes()
    try:
        previous = json.loads(data)
        if not isinstance(previous, dict) or previous.get("format") != FORMAT:
            raise ValueError
        if previous.get("policy_sha256") != digests or previous.get("episodes") != episodes:
            return {}
        return {(r["scene"], r["scene_seed"]): r for r in (_row(r, len(digests)) for r in previous["row_results"])}
    except (ValueError, KeyError, TypeError):  # JSONDecodeError is a ValueError
        aside = keep_aside(path, data, path.parent)
        log(f"{path} is not the whole output of release runs (kept as {aside.name}): every row is scored again")
        return {}


def _row(row, seeds: int) -> dict:
    """``row`` of an earlier output if it has a scored row's shape (one result per seed); ``ValueError`` otherwise."""
    ok = (isinstance(row, dict) and row.get("scene") in SCENE_KINDS
          and (row.get("scene_seed") is None or type(row.get("scene_seed")) is int)
          and isinstance(row.get("per_seed"), list) and len(row["per_seed"]) == seeds
          and all(isinstance(r, dict) and isinstance(r.get("success_rate"), (int, float)) and isinstance(r.get("counts"), dict)
                  for r in row["per_seed"]))
    if not ok:
        raise ValueError
    return row


def _write(out: Path, runs: list[dict], digests: list[str], episodes: int, command: str, done: dict, t0: float,
           final: bool) -> dict:
    out.parent.mkdir(parents=True, exist_ok=True)
    seeds = []
    for i, r in enumerate(runs):
        res = r["result"]
        seeds.append({"seed": r["seed"], "run_dir": portable(r["dir"]), "policy_sha256": digests[i],
                      "policy_env_steps": res.get("policy_env_steps"),
                      "selection_success_rate": shipped_score(res),
                      "validation_curve": res.get("eval_curve"), "training_wall_clock_s": res.get("wall_clock_s"),
                      "process_wall_clock_s": res.get("process_wall_clock_s"), "training_flops": res.get("training_flops"),
                      "updates": res.get("updates"), "env_steps": res.get("env_steps"), "commands": res.get("commands"),
                      "cut_by_time_budget": res.get("cut_by_time_budget"), "rows": seed_rows(done, i)})
    first = runs[0]["result"]
    result = {"format": FORMAT, "command": command, "preset": "runs", "overrides": [],
              "device": first.get("device"), "machine": first.get("machine"), "episodes": episodes,
              "seeds_trained": [r["seed"] for r in runs], "policy_sha256": digests, "env_steps": first.get("env_steps"),
              "total_env_steps": first["config"]["train"]["total_env_steps"],
              "training_wall_clock_s": sum(r["result"].get("wall_clock_s") or 0 for r in runs),
              "scoring_wall_clock_s": round(time.perf_counter() - t0, 1), "checkpoint_bytes": first.get("checkpoint_bytes"),
              "complete": final and len(done) == len(TABLE_ROWS) and not any(s["cut_by_time_budget"] for s in seeds),
              "config": first["config"], "seeds": seeds, "summary": summary(seeds), "pooled": pooled(seeds), "row_results": list(done.values())}
    atomic_write_bytes(out.with_suffix(".json"), (json.dumps(result, indent=1) + "\n").encode())
    if final:
        atomic_write_bytes(out.with_suffix(".md"), markdown(result, TRAINING).encode())
        plot(result, out.with_suffix(".png"))
    return result
