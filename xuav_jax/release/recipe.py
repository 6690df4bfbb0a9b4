"""A recipe as a distribution over seeds: its policies, one per seed, on Table I's rows, and their table.

:func:`score_rows` flies the policies of one recipe (a leading seed axis) on the rows of Table I
(:data:`xuav_jax.scenes.splits.TABLE_ROWS`), all seeds in one rollout per row, each with the
episodes of ``python -m xuav_jax.eval`` (seed 0), in the env the recipe trained in with the
row's scene and layout (:func:`row_config`: its camera, grid, reward, wind and episode length;
one layout, the paper's centre start).  :func:`summary`, :func:`markdown` and :func:`plot` make
the table of a result: a row per seed, then min / median / mean per row and how many seeds
meet the paper's number.  Nothing here picks a seed: the table reports every seed.
``release seeds`` (:mod:`.seeds`) and ``release runs`` (:mod:`.runs`) fill the result.
"""

from __future__ import annotations

import dataclasses
import statistics
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp

from xuav_jax.files import save_figure
from xuav_jax.sac.checkpoint import load_policy_params
from xuav_jax.sac.selection import success_rates
from xuav_jax.scenes.splits import PAPER, TABLE_ROWS
from xuav_jax.sim.env import EnvConfig, make_env
from xuav_jax.sim.features import NUM_ACTIONS

ROWS = {"all": TABLE_ROWS, "committed": tuple(r for r in TABLE_ROWS if r[1] is None)}
"""the rows a table may score: all eight, or the two committed scenes (a quick look)"""


def row_config(trained: EnvConfig, scene: str, scene_seed: int | None) -> EnvConfig:
    """The env a Table I row flies for policies trained in ``trained``: that config with the
    row's scene and layout (one layout, not the training tiles), in calm air with a noiseless
    camera as Table I is (a wind recipe's training mixture is its own study: experiments.wind_recipe)."""
    calm = EnvConfig()
    return dataclasses.replace(trained, scene=scene, scene_seed=scene_seed, layouts=1, wind=calm.wind,
                               depth_noise=calm.depth_noise, calm_share=calm.calm_share)


def stacked_policies(paths: list[Path], trained: EnvConfig):
    """The policies at ``paths`` (each a ``policy.msgpack`` with its card), a leading seed axis;
    every card's contract checked against ``trained``'s (``ContractMismatchError``)."""
    loaded = [load_policy_params(p, action_size=NUM_ACTIONS, contract=trained.contract)[0] for p in paths]
    return jax.tree.map(lambda *x: jnp.stack(x), *loaded)


def score_rows(trained: EnvConfig, params, episodes: int, rows=TABLE_ROWS, done: dict | None = None,
               on_row: Callable[[dict, dict], None] | None = None) -> dict:
    """Fly the stacked policies ``params`` (trained in ``trained``) on each of ``rows`` not in
    ``done``: ``episodes`` each, eval's episodes (seed 0's keys) for every seed, in
    :func:`row_config`'s env with the paper's centre start.  ``on_row(row, done)`` hears each row
    as it is scored.  Returns ``done``: ``(scene, scene_seed) -> {"scene", "scene_seed",
    "per_seed": [{"success_rate", "counts"}, ...]}`` in the order scored."""
    done = {} if done is None else done
    seeds = int(jax.tree.leaves(params)[0].shape[0])
    keys = jnp.tile(jax.random.split(jax.random.PRNGKey(0), episodes), (seeds, 1))
    for scene, scene_seed in rows:
        if (scene, scene_seed) in done:
            continue
        env = make_env(row_config(trained, scene, scene_seed)).fixed_start()
        row = {"scene": scene, "scene_seed": scene_seed, "per_seed": success_rates(env, params, episodes, keys)}
        done[(scene, scene_seed)] = row
        if on_row is not None:
            on_row(row, done)
    return done


def shipped_score(result: dict) -> float | None:
    """A run's in-run validation score of the policy it shipped (its ``eval_curve`` at ``policy_env_steps``)."""
    curve = result.get("eval_curve") or {}
    scores = dict(zip(curve.get("env_steps", []), curve.get("success_rate", [])))
    return scores.get(result.get("policy_env_steps"))


def row_line(row: dict) -> str:
    """``suburban committed: 97 95``: a scored row's success per seed, in percent."""
    return f"{row['scene']} {row['scene_seed'] or 'committed'}: " + " ".join(f"{100 * r['success_rate']:.0f}" for r in row["per_seed"])


def seed_rows(done: dict, i: int) -> list[dict]:
    """Seed ``i``'s rows of ``done`` (:func:`score_rows`): ``{"scene", "scene_seed", "success_rate", "counts"}``."""
    return [{"scene": d["scene"], "scene_seed": d["scene_seed"], **d["per_seed"][i]} for d in done.values()]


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


POOLED_BAR = {"suburban": 0.97, "urban": 0.98}
"""a seed's bar on its 400 episodes per scene pooled (issue 44): a row of 100 near 98% moves 1.4 points by chance alone"""


def pooled(seeds: list[dict]) -> list[dict]:
    """Per scene kind: each seed's rows pooled (all its episodes of that kind), then min / median
    over the seeds and how many reach :data:`POOLED_BAR`."""
    out = []
    for scene in ("suburban", "urban"):
        per_seed = []
        for s in seeds:
            rows = [r for r in s["rows"] if r["scene"] == scene and "counts" in r]
            n = sum(sum(r["counts"].values()) for r in rows)
            if n:
                per_seed.append({"seed": s["seed"], "success_rate": sum(r["counts"]["success"] for r in rows) / n, "episodes": n})
        if per_seed:
            rates = [p["success_rate"] for p in per_seed]
            out.append({"scene": scene, "min": min(rates), "median": statistics.median(rates), "bar": POOLED_BAR[scene],
                        "seeds_meeting_bar": sum(r >= POOLED_BAR[scene] - 1e-9 for r in rates), "per_seed": per_seed})
    return out


def markdown(result: dict, training: str) -> str:
    """The seeds table of ``result``: a row per seed (one cut by a wall-clock budget marked
    incomplete, and why below the table), then min / median / mean and how many seeds meet the
    paper.  ``training`` says how the training time was spent (``one program``)."""
    label = lambda r: r["scene"] + ("" if r["scene_seed"] is None else f" {r['scene_seed']}")  # noqa: E731
    lines = [f"Recipe `{result['preset']}` ({', '.join(result['overrides']) or 'as committed'}), {len(result['seeds'])} seeds, "
             f"{result['episodes']} episodes per row; {result['device']}; training {result['training_wall_clock_s']:.0f} s for all seeds "
             f"({training}), {result['env_steps']:,} of {result['total_env_steps']:,} env steps each"
             + ("" if result["complete"] else " (**incomplete**)") + ".", "",
             "| seed | " + " | ".join(label(r) for r in result["summary"]) + " | policy from env step | validation |",
             "|---" * (len(result["summary"]) + 3) + "|"]
    for s in result["seeds"]:
        lines.append(f"| {s['seed']}{' (incomplete)' if s.get('cut_by_time_budget') else ''} | "
                     + " | ".join(f"{100 * r['success_rate']:.0f}" for r in s["rows"])
                     + f" | {s['policy_env_steps']:,} | "
                     + ("-" if s["selection_success_rate"] is None else f"{100 * s['selection_success_rate']:.1f}") + " |")
    for key in ("min", "median", "mean"):
        lines.append(f"| **{key}** | " + " | ".join(f"{100 * r[key]:.1f}" for r in result["summary"]) + " | | |")
    lines.append("| meets the paper | " + " | ".join(f"{r['seeds_meeting_paper']}/{r['seeds']}" for r in result["summary"]) + " | | |")
    for p in result.get("pooled") or pooled(result["seeds"]):
        lines += ["", f"{p['scene']}, each seed's {p['per_seed'][0]['episodes']} episodes pooled: "
                  + ", ".join(f"seed {q['seed']} {100 * q['success_rate']:.2f}%" for q in p["per_seed"])
                  + f"; min {100 * p['min']:.2f}%, median {100 * p['median']:.2f}%; {p['seeds_meeting_bar']}/{len(p['per_seed'])} "
                  f"seeds reach {100 * p['bar']:.0f}%."]
    cut = [f"Seed {s['seed']}: {s['cut_by_time_budget']}." for s in result["seeds"] if s.get("cut_by_time_budget")]
    return "\n".join(lines + ([""] + cut if cut else [])) + "\n"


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
