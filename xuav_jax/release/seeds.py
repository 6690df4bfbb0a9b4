"""``release seeds``: a training recipe as a distribution over seeds, trained in one program.

:func:`run_seeds` trains the seeds of a config through the front door every training uses
(:meth:`xuav_jax.sac.run.Run.train` with several seeds: one loop, one run folder, one
checkpoint, one selection rule per seed, the same checks and lock), then flies each seed's
chosen policy on the rows of Table I (:func:`xuav_jax.release.recipe.score_rows`: the env the
seeds trained in, each row's scene and layout), 100 episodes per row by default.  Writes
``<out>.json`` (a list ``seeds`` of ``{"seed", "rows": [{"scene", "scene_seed",
"success_rate", "counts"}], "cut_by_time_budget"}`` and the min / median / mean per row),
``<out>.md`` and ``<out>.png`` (one dot per seed per row, the paper's 95% and 97% drawn in).
Killed, it resumes: the training from the run folder's checkpoint (exactly), the rows already
scored from ``<out>.json``.  A run a user's ``train.time_budget_s`` cut says so
(``"cut_by_time_budget"``, ``"complete": false``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

import jax

from xuav_jax import tree
from xuav_jax.files import atomic_write_bytes, locate
from xuav_jax.release.recipe import markdown, plot, pooled, row_line, score_rows, seed_rows, shipped_score, stacked_policies, summary
from xuav_jax.sac.run import Run
from xuav_jax.scenes.splits import TABLE_ROWS

FORMAT = "xuav_jax.recipe/1"
TRAINING = "one program"
"""how the seeds' training time was spent, for :func:`xuav_jax.release.recipe.markdown`"""


def run_seeds(config, preset: str, overrides: list[str], seeds: list[int], episodes: int, run: Run, out: Path,
              command: str, rows=TABLE_ROWS, log: Callable[[str], None] = lambda line: None) -> dict:
    """Train ``seeds`` of ``config`` in one program in ``run``'s folder (resumed where it holds
    this recipe's checkpoint; :meth:`xuav_jax.sac.run.Run.train` checks and locks it), score the
    Table I ``rows``, write ``out``.*; the result."""
    device = jax.devices()[0]
    t0 = time.perf_counter()

    def opening(resuming: bool, meta) -> None:
        if resuming:
            log(f"resuming {run.dir} at env step {meta['env_steps']:,}")
        log(f"training {len(seeds)} seeds of the {preset} recipe in one program on {device.device_kind}: "
            f"{config.train.total_env_steps:,} env steps each; files in {run.dir}/")

    def progress(rows, points):
        if points:
            log(f"[{rows[0]['env_steps']:,} steps, {time.perf_counter() - t0:.0f} s] validation: "
                + " ".join(f"{100 * p['success_rate']:.1f}" for p in points))

    trained = run.train(config, env_name=config.env.scene, seeds=seeds, resume="if-checkpoint", progress_fn=progress, command=command,
                        before_training=opening, notify=lambda line: log(f"warning: {line}"))
    per_seed = trained["per_seed"] if len(seeds) > 1 else [trained]
    train_s = time.perf_counter() - t0
    if trained.get("cut_by_time_budget"):
        log(f"{trained['cut_by_time_budget']}: the table is of those policies, not of the recipe")
    params = stacked_policies([locate(r["run_dir"]) / "policy" for r in per_seed], config.env)
    previous = json.loads(out.with_suffix(".json").read_text()) if out.with_suffix(".json").is_file() else {}
    same = previous.get("seeds_trained") == seeds and previous.get("env_steps") == trained["env_steps"] \
        and previous.get("config") == json.loads(json.dumps(trained["config"]))
    done = {(r["scene"], r["scene_seed"]): r for r in previous.get("row_results", []) if same}
    record = dict(out=out, preset=preset, overrides=overrides, seeds=seeds, episodes=episodes, command=command,
                  config=config, trained=trained, per_seed=per_seed, device=device, train_s=train_s, t0=t0)

    def scored(row: dict, done: dict) -> None:
        log(row_line(row))
        _write(done=done, final=False, **record)

    done = score_rows(config.env, params, episodes, rows, done, on_row=scored)
    return _write(done=done, final=True, **record)


def _write(out: Path, preset, overrides, seeds, episodes, command, config, trained, per_seed, done: dict, device,
           train_s: float, t0: float, final: bool) -> dict:
    out.parent.mkdir(parents=True, exist_ok=True)
    cut = trained.get("cut_by_time_budget")
    rows_by_seed = [{"seed": s, "policy_env_steps": r["policy_env_steps"],
                     "selection_success_rate": shipped_score(r),
                     "validation_curve": r["eval_curve"], "cut_by_time_budget": cut, "rows": seed_rows(done, i)}
                    for i, (s, r) in enumerate(zip(seeds, per_seed))]
    result = {"format": FORMAT, "command": command, "preset": preset, "overrides": list(overrides),
              "device": f"{device.platform}: {device.device_kind}", "machine": trained.get("machine"), "episodes": episodes,
              "seeds_trained": seeds, "env_steps": trained["env_steps"], "training_wall_clock_s": round(train_s, 1),
              "training_loop_wall_clock_s": trained["wall_clock_s"], "wall_clock_s": round(time.perf_counter() - t0, 1),
              "total_env_steps": config.train.total_env_steps, "checkpoint_bytes": trained.get("checkpoint_bytes"),
              "cut_by_time_budget": cut,
              "complete": final and len(done) == len(TABLE_ROWS) and not cut and trained["env_steps"] >= config.train.total_env_steps,
              "config": tree.to_dict(config), "seeds": rows_by_seed, "summary": summary(rows_by_seed), "pooled": pooled(rows_by_seed),
              "row_results": list(done.values())}
    atomic_write_bytes(out.with_suffix(".json"), (json.dumps(result, indent=1) + "\n").encode())
    if final:
        atomic_write_bytes(out.with_suffix(".md"), markdown(result, TRAINING).encode())
        plot(result, out.with_suffix(".png"))
    return result
