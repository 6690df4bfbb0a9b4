"""A training recipe as a distribution over seeds: every seed's policy on every Table I row.

``python -m xuav_jax.release seeds --preset cpu --seeds 0-7`` (:func:`run_seeds`) trains the
seeds of a preset in one program through the front door every training uses
(:meth:`xuav_jax.sac.run.Run.train` with several seeds: one loop, one run folder, one
checkpoint, one selection rule per seed, the same checks and lock), then flies each seed's
chosen policy on the rows of Table I (:data:`xuav_jax.scenes.splits.TABLE_ROWS`: the committed
suburban and urban scenes and the unseen layouts 1-3 of each), 100 episodes per row with the
episodes of ``python -m xuav_jax.eval`` (seed 0).  Nothing here picks a seed or a recipe: the
table reports every seed.  Writes ``<out>.json`` (a list ``seeds`` of ``{"seed", "rows":
[{"scene", "scene_seed", "success_rate", "counts"}]}`` and the min / median / mean per row),
``<out>.md`` and ``<out>.png`` (one dot per seed per row, the paper's 95% and 97% drawn in).
Killed, it resumes: the training from the run folder's checkpoint (exactly), the rows already
scored from ``<out>.json``.  The preset's wall-clock cap (sized for one seed) is off unless
``--set`` gives one; a table of a run the cap stopped says so (``"complete": false``).
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

from xuav_jax.files import atomic_write_bytes, locate, save_figure
from xuav_jax.sac.run import Run
from xuav_jax.scenes.splits import PAPER, TABLE_ROWS
from xuav_jax.sim.features import NUM_ACTIONS

FORMAT = "xuav_jax.recipe/1"


def summary(seeds: list[dict]) -> list[dict]:
    """Per row: min, median, mean success over the seeds and how many meet the paper's number."""
    out = []
    for scene, scene_seed in TABLE_ROWS:
        rates = [r["success_rate"] for s in seeds for r in s["rows"] if (r["scene"], r["scene_seed"]) == (scene, scene_seed)]
        if rates:
            out.append({"scene": scene, "scene_seed": scene_seed, "min": min(rates), "median": statistics.median(rates),
                        "mean": sum(rates) / len(rates), "seeds": len(rates),
                        "seeds_meeting_paper": sum(r >= PAPER[scene] for r in rates), "paper": PAPER[scene]})
    return out


def markdown(result: dict) -> str:
    """The seeds table: a row per seed, then min / median / mean and how many seeds meet the paper."""
    label = lambda r: r["scene"] + ("" if r["scene_seed"] is None else f" {r['scene_seed']}")  # noqa: E731
    lines = [f"Recipe `{result['preset']}` ({', '.join(result['overrides']) or 'as committed'}), {len(result['seeds'])} seeds, "
             f"{result['episodes']} episodes per row; {result['device']}; training {result['training_wall_clock_s']:.0f} s for all seeds "
             f"(one program), {result['env_steps']:,} of {result['total_env_steps']:,} env steps each"
             + ("" if result["complete"] else " (**incomplete**)") + ".", "",
             "| seed | " + " | ".join(label(r) for r in result["summary"]) + " | policy from env step | validation |",
             "|---" * (len(result["summary"]) + 3) + "|"]
    for s in result["seeds"]:
        lines.append(f"| {s['seed']} | " + " | ".join(f"{100 * r['success_rate']:.0f}" for r in s["rows"])
                     + f" | {s['policy_env_steps']:,} | "
                     + ("-" if s["selection_success_rate"] is None else f"{100 * s['selection_success_rate']:.1f}") + " |")
    for key in ("min", "median", "mean"):
        lines.append(f"| **{key}** | " + " | ".join(f"{100 * r[key]:.1f}" for r in result["summary"]) + " | | |")
    lines.append("| meets the paper | " + " | ".join(f"{r['seeds_meeting_paper']}/{r['seeds']}" for r in result["summary"]) + " | | |")
    return "\n".join(lines) + "\n"


def plot(result: dict, path: Path) -> None:
    """One dot per seed per row, the median as a bar, the paper's number dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["summary"]
    fig, ax = plt.subplots(figsize=(9, 4))
    for i, row in enumerate(rows):
        rates = [r["success_rate"] for s in result["seeds"] for r in s["rows"] if (r["scene"], r["scene_seed"]) == (row["scene"], row["scene_seed"])]
        ax.plot([i + 0.06 * (j - len(rates) / 2) for j in range(len(rates))], [100 * r for r in rates], "o", ms=5, alpha=0.8,
                color="#1565c0" if row["scene"] == "suburban" else "#6a1b9a")
        ax.plot([i - 0.3, i + 0.3], [100 * row["median"]] * 2, color="k", lw=1.5)
        ax.plot([i - 0.35, i + 0.35], [100 * PAPER[row["scene"]]] * 2, color="#d32f2f", lw=1, ls="--")
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([r["scene"] + ("\ncommitted" if r["scene_seed"] is None else f"\nseed {r['scene_seed']}") for r in rows])
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(min(80, min(100 * r["min"] for r in rows) - 2), 100.5)
    ax.set_title(f"{result['preset']} recipe, {len(result['seeds'])} seeds: dots = seeds, black = median, red dashed = the paper")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def run_seeds(config, preset: str, overrides: list[str], seeds: list[int], episodes: int, run: Run, out: Path,
              command: str, rows=TABLE_ROWS, log=print) -> dict:
    """Train ``seeds`` of ``config`` in one program in ``run``'s folder (resumed where it holds
    this recipe's checkpoint; :meth:`xuav_jax.sac.run.Run.train` checks and locks it), score the
    Table I ``rows``, write ``out``.*."""
    import jax

    from xuav_jax.sac.checkpoint import load_policy_params
    from xuav_jax.sac.selection import success_rates
    from xuav_jax.sim.env import EnvConfig, make_env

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

    trained = run.train(config, env_name=config.env.scene, seeds=seeds, resume=None, progress_fn=progress, command=command,
                        before_training=opening)
    per_seed = trained["per_seed"] if len(seeds) > 1 else [trained]
    train_s = time.perf_counter() - t0
    if trained["env_steps"] < config.train.total_env_steps:
        log(f"training stopped by the wall-clock cap (train.time_budget_s) at {trained['env_steps']:,} of "
            f"{config.train.total_env_steps:,} env steps: the table is of those policies, not of the recipe")
    stacked = [load_policy_params(locate(r["run_dir"]) / "policy", action_size=NUM_ACTIONS,
                                  contract=config.env.contract)[0] for r in per_seed]
    params = jax.tree.map(lambda *x: jax.numpy.stack(x), *stacked)
    previous = json.loads(out.with_suffix(".json").read_text()) if out.with_suffix(".json").is_file() else {}
    same = previous.get("seeds_trained") == seeds and previous.get("env_steps") == trained["env_steps"] \
        and previous.get("config") == json.loads(json.dumps(trained["config"]))
    done = {(r["scene"], r["scene_seed"]): r for r in previous.get("row_results", []) if same}
    keys = jax.numpy.tile(jax.random.split(jax.random.PRNGKey(0), episodes), (len(seeds), 1))  # eval's episodes, every seed
    for scene, scene_seed in rows:
        if (scene, scene_seed) not in done:
            # the paper's row env, seen by the camera the seeds were trained with (its grid: their inputs)
            row_env = make_env(EnvConfig(scene=scene, scene_seed=scene_seed, camera=config.env.camera))
            rates = success_rates(row_env, params, episodes, keys)
            done[(scene, scene_seed)] = {"scene": scene, "scene_seed": scene_seed, "per_seed": rates}
            log(f"{scene} {scene_seed or 'committed'}: " + " ".join(f"{100 * r['success_rate']:.0f}" for r in rates))
            _write(out, preset, overrides, seeds, episodes, command, config, trained, per_seed, done, device, train_s, t0,
                   final=False)
    return _write(out, preset, overrides, seeds, episodes, command, config, trained, per_seed, done, device, train_s, t0,
                  final=True)


def _write(out: Path, preset, overrides, seeds, episodes, command, config, trained, per_seed, done: dict, device,
           train_s: float, t0: float, final: bool) -> dict:
    from xuav_jax import tree

    out.parent.mkdir(parents=True, exist_ok=True)
    rows_by_seed = []
    for i, (s, r) in enumerate(zip(seeds, per_seed)):
        rows = [{"scene": d["scene"], "scene_seed": d["scene_seed"], **d["per_seed"][i]} for d in done.values()]
        rows_by_seed.append({"seed": s, "policy_env_steps": r["policy_env_steps"],
                             "selection_success_rate": max(r["eval_curve"]["success_rate"], default=None),
                             "validation_curve": r["eval_curve"], "rows": rows})
    result = {"format": FORMAT, "command": command, "preset": preset, "overrides": list(overrides),
              "device": f"{device.platform}: {device.device_kind}", "machine": trained.get("machine"), "episodes": episodes,
              "seeds_trained": seeds, "env_steps": trained["env_steps"], "training_wall_clock_s": round(train_s, 1),
              "training_loop_wall_clock_s": trained["wall_clock_s"], "wall_clock_s": round(time.perf_counter() - t0, 1),
              "total_env_steps": config.train.total_env_steps, "checkpoint_bytes": trained.get("checkpoint_bytes"),
              "complete": final and len(done) == len(TABLE_ROWS) and trained["env_steps"] >= config.train.total_env_steps,
              "config": tree.to_dict(config), "seeds": rows_by_seed, "summary": summary(rows_by_seed),
              "row_results": list(done.values())}
    atomic_write_bytes(out.with_suffix(".json"), (json.dumps(result, indent=1) + "\n").encode())
    if final:
        atomic_write_bytes(out.with_suffix(".md"), markdown(result).encode())
        plot(result, out.with_suffix(".png"))
    return result
