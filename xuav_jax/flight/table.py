"""The paper's Table I: a policy's episodes on a scene, counted by outcome, recorded and drawn.

:func:`evaluate` runs the episodes in parallel with the deterministic policy (the mean
action); episode ``k`` uses the ``k``-th reset key of ``seed``, so the same seed gives the same
goals, flights and table, and "episode 2" means the same flight everywhere.  It writes, under
``out_dir``: ``table.json`` (counts, success rate, settings, timing), ``topview.png``
(obstacle footprints, start, goals and every trajectory by outcome: Fig. 4) and
``episodes.npz`` (:mod:`xuav_jax.flight.recording`, what explanations and reports read).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from xuav_jax.files import atomic_write_bytes, save_figure
from xuav_jax.flight import policy as policies
from xuav_jax.flight import recording
from xuav_jax.sim.env import OUTCOMES, EnvConfig, make_env
from xuav_jax.sim.rollout import outcome_counts, run_episodes

TABLE_COLUMNS = ("Success", "Fail: Obstacle", "Fail: Time-limit", "Fail: Out of bounds")
_OUTCOME_OF_COLUMN = ("success", "crash", "time_limit", "out_of_bounds")
MAX_EPISODES_PER_BATCH = 4096
"""episodes flown at once; more run in batches of this many (a 500-step recording of 4096
episodes holds about 0.5 GB)"""


def format_table(rows: list[dict]) -> str:
    """The paper's Table I layout, one row per (scene, policy)."""
    head = ["Environment"] + list(TABLE_COLUMNS) + ["Success Rate"]
    body = []
    for r in rows:
        counts = [r["counts"][k] for k in _OUTCOME_OF_COLUMN]
        body.append([r["label"]] + [str(c) for c in counts] + [f"{100.0 * r['success_rate']:.1f}%"])
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    lines = [" | ".join(h.ljust(widths[0]) if i == 0 else h.rjust(widths[i]) for i, h in enumerate(head))]
    for b in body:
        lines.append(" | ".join(c.ljust(widths[0]) if i == 0 else c.rjust(widths[i]) for i, c in enumerate(b)))
    return "\n".join(lines)


def row_label(config: EnvConfig, policy: str) -> str:
    """``urban``, ``suburban (seed 3)``, ``urban straight``: the table's first column."""
    label = config.scene if config.scene_seed is None else f"{config.scene} (seed {config.scene_seed})"
    return label + ("" if policy == "sac" else f" {policy}")


def evaluate(config: EnvConfig, episodes: int, seed: int, policy: str, checkpoint: str | None, out_dir: Path,
             quiet: bool = False, plot: bool = True, devices: int | None = 1, env=None) -> dict:
    """Fly ``episodes`` episodes of ``policy`` on the env of ``config``; write the table, the
    recording and the figure under ``out_dir``; return the table row.

    ``devices``: split the episodes over this many local devices (``None``: all); episode ``k``
    keeps its index and results, whatever the count.  ``env``: an already built env of ``config``.
    """
    import jax
    from tqdm import tqdm

    policy_fn, desc = policies.load(policy, checkpoint, config.contract)  # a policy of another contract: before the env
    env = env or make_env(config)
    jitted = jax.jit(policy_fn)
    bar = tqdm(total=episodes, desc=row_label(config, policy), unit="ep", disable=quiet, leave=False)
    t0 = time.perf_counter()
    rec = _run_in_batches(env, jitted, episodes, seed, devices, bar)
    seconds = time.perf_counter() - t0
    bar.close()
    counts = outcome_counts(rec["outcome"])
    row = {
        "label": row_label(config, policy), "scene": config.scene, "scene_seed": config.scene_seed, "episodes": episodes,
        "seed": seed, "counts": counts, "success_rate": counts["success"] / episodes, "seconds": round(seconds, 2), **desc,
    }
    changed = {k: v for k, v in dataclasses.asdict(config).items()
               if k not in ("scene", "scene_seed") and v != dataclasses.asdict(EnvConfig())[k]}
    if changed:
        row["env_overrides"] = changed
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tag = "" if policy == "sac" else f"_{policy}"
    recording.write(out_dir / f"episodes{tag}.npz", rec, scene=config.scene,
                    scene_seed=-1 if config.scene_seed is None else config.scene_seed, seed=seed, policy=policy,
                    checkpoint=desc.get("checkpoint", ""), checkpoint_sha256=desc.get("checkpoint_sha256", ""),
                    grid_rows=config.camera.grid_rows, grid_cols=config.camera.grid_cols)
    atomic_write_bytes(out_dir / f"table{tag}.json", (json.dumps(row, indent=2) + "\n").encode())
    if plot:
        plot_topview(env.scene_model, rec, out_dir / f"topview{tag}.png", f"{row['label']}: {100 * row['success_rate']:.0f}% success")
    return row


def _run_in_batches(env, policy_fn, episodes: int, seed: int, devices, bar) -> dict:
    """:func:`run_episodes` of ``episodes`` in batches of at most :data:`MAX_EPISODES_PER_BATCH`
    (episode ``k`` keeps the ``k``-th key of ``seed`` whatever the batching), joined."""
    import jax
    import numpy as np

    if episodes <= MAX_EPISODES_PER_BATCH:
        return run_episodes(env, policy_fn, episodes, seed=seed, record=True, progress=lambda d: bar.update(d - bar.n),
                            devices=devices)
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    parts = []
    for start in range(0, episodes, MAX_EPISODES_PER_BATCH):
        done0 = bar.n
        sub = keys[start:start + MAX_EPISODES_PER_BATCH]
        parts.append(_episodes_with_keys(env, policy_fn, sub, devices, lambda d, b=done0: bar.update(b + d - bar.n)))
    steps = max(p["obs"].shape[0] for p in parts)
    pad = lambda a, t: np.concatenate([a, np.repeat(a[-1:], t - a.shape[0], 0)]) if a.shape[0] < t else a  # noqa: E731
    out = {k: np.concatenate([p[k] for p in parts]) for k in ("outcome", "length", "return", "goal")}
    for k, t in (("obs", steps), ("action", steps), ("xy", steps + 1), ("yaw", steps + 1)):
        out[k] = np.concatenate([pad(p[k], t) for p in parts], axis=1)
    return out


def _episodes_with_keys(env, policy_fn, keys, devices, progress) -> dict:
    """:func:`run_episodes` with these reset keys (one per episode)."""
    return run_episodes(env, policy_fn, keys.shape[0], keys=keys, record=True, progress=progress, devices=devices)


def plot_topview(model, rec: dict, path: Path, title: str) -> None:
    """Fig. 4 analogue: obstacles, start, goals and trajectories coloured by outcome."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from xuav_jax.flight.topview import draw_obstacles

    colours = {"success": "#1565c0", "crash": "#d32f2f", "time_limit": "#ff8f00", "out_of_bounds": "#6a1b9a"}
    fig, ax = plt.subplots(figsize=(8, 8))
    draw_obstacles(ax, model)
    for k in range(len(rec["outcome"])):
        name = OUTCOMES[int(rec["outcome"][k])]
        n = int(rec["length"][k]) + 1
        xy = rec["xy"][:n, k]
        ax.plot(xy[:, 0], xy[:, 1], color=colours.get(name, "k"), lw=0.8, alpha=0.8)
        ax.plot(*rec["goal"][k], marker="*", color=colours.get(name, "k"), ms=6)
    ax.plot(0, 0, marker="o", color="k", ms=7)
    handles = [plt.Line2D([], [], color=c, label=n.replace("_", " ")) for n, c in colours.items()]
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
