"""``python -m xuav_jax.eval --scene urban``: the paper's Table I for a policy on a scene.

Runs ``--episodes`` episodes in parallel (vmapped), each with a random goal 120 m away, with
the deterministic policy (the mean action).  Episode ``k`` uses the ``k``-th reset key of
``--seed``, so the same seed gives the same goals, flights and table, and ``--episode 2``
means the same flight everywhere.  Prints the table in the paper's form and writes, under
``runs/eval/<scene>/`` (or ``--out``):

* ``table.json``  the counts and success rate (plus settings and timing);
* ``topview.png`` obstacle footprints, start, goals and every trajectory by outcome (Fig. 4);
* ``episodes.npz`` per step: position, yaw, the 29 features, both actions; per episode: goal,
  outcome, length; what ``python -m xuav_jax.explain`` reads.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from xuav_jax._cli import OneLineParser
from xuav_jax.scenes import SCENE_KINDS

DEFAULT_POLICY = Path(__file__).resolve().parent.parent / "assets" / "policies" / "suburban_sac.msgpack"
TABLE_COLUMNS = ("Success", "Fail: Obstacle", "Fail: Time-limit", "Fail: Out of bounds")
_OUTCOME_OF_COLUMN = ("success", "crash", "time_limit", "out_of_bounds")


class UsageError(Exception):
    """A bad argument: one line, exit status 2."""


def format_table(rows: list[dict]) -> str:
    """The paper's Table I layout, one row per (scene, policy)."""
    head = ["Environment"] + list(TABLE_COLUMNS) + ["Success Rate"]
    lines = []
    body = []
    for r in rows:
        counts = [r["counts"][k] for k in _OUTCOME_OF_COLUMN]
        body.append([r["label"]] + [str(c) for c in counts] + [f"{100.0 * r['success_rate']:.1f}%"])
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    lines.append(" | ".join(h.ljust(widths[0]) if i == 0 else h.rjust(widths[i]) for i, h in enumerate(head)))
    for b in body:
        lines.append(" | ".join(c.ljust(widths[0]) if i == 0 else c.rjust(widths[i]) for i, c in enumerate(b)))
    return "\n".join(lines)


def policy_digest(path) -> str:
    """SHA-256 of a policy file's bytes: a recording names the weights that flew it."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def load_policy_fn(policy: str, checkpoint: str | None):
    """``(policy_fn, description)`` for ``--policy sac|straight``."""
    if policy == "straight":
        from xuav_jax.baselines import straight_policy

        return straight_policy, {"policy": "straight"}
    from xuav_jax import features
    from xuav_jax.sac import CheckpointError, load_policy

    path = Path(checkpoint) if checkpoint else DEFAULT_POLICY
    try:
        fn, card = load_policy(path, features.NUM_FEATURES, features.NUM_ACTIONS)
    except CheckpointError as e:
        raise UsageError(str(e)) from None
    return fn, {"policy": "sac", "checkpoint": str(path), "checkpoint_sha256": policy_digest(path),
                "card_env_steps": card.get("env_steps")}


def evaluate(scene: str, episodes: int, seed: int, scene_seed: int | None, policy: str,
             checkpoint: str | None, out_dir: Path, quiet: bool = False, plot: bool = True,
             devices: int | None = 1, env_overrides: dict | None = None) -> dict:
    """Run the episodes, write table/recording/figure under ``out_dir``; returns the row.

    ``env_overrides``: :class:`xuav_jax.env.EnvConfig` fields to change (experiments only, e.g.
    ``random_start_prob``; the table's command uses the defaults).

    ``devices``: split the episodes over this many local devices (``None``: all); episode
    ``k`` keeps its index and results, whatever the count.
    """
    import jax
    from tqdm import tqdm

    from xuav_jax.env import OUTCOMES, make_env
    from xuav_jax.rollout import outcome_counts, run_episodes

    policy_fn, desc = load_policy_fn(policy, checkpoint)
    env = make_env(scene, scene_seed, **(env_overrides or {}))
    jitted = jax.jit(policy_fn)
    bar = tqdm(total=episodes, desc=f"{scene} {policy}", unit="ep", disable=quiet, leave=False)

    def progress(done: int):
        bar.update(done - bar.n)

    t0 = time.perf_counter()
    rec = run_episodes(env, jitted, episodes, seed=seed, record=True, progress=progress, devices=devices)
    seconds = time.perf_counter() - t0
    bar.close()
    counts = outcome_counts(rec["outcome"])
    label = scene if scene_seed is None else f"{scene} (seed {scene_seed})"
    if policy == "straight":
        label += " straight"
    row = {
        "label": label, "scene": scene, "scene_seed": scene_seed, "episodes": episodes, "seed": seed,
        "counts": counts, "success_rate": counts["success"] / episodes, "seconds": round(seconds, 2), **desc,
    }
    if env_overrides:
        row["env_overrides"] = dict(env_overrides)
    out_dir.mkdir(parents=True, exist_ok=True)
    tag = "" if policy == "sac" else f"_{policy}"
    (out_dir / f"table{tag}.json").write_text(json.dumps(row, indent=2) + "\n")
    np.savez_compressed(
        out_dir / f"episodes{tag}.npz",
        xy=rec["xy"].astype(np.float32), yaw=rec["yaw"].astype(np.float32),
        obs=rec["obs"].astype(np.float32), action=rec["action"].astype(np.float32),
        goal=rec["goal"].astype(np.float32), outcome=rec["outcome"].astype(np.int32),
        length=rec["length"].astype(np.int32), outcome_names=np.array(OUTCOMES),
        scene=np.array(scene), scene_seed=np.array(-1 if scene_seed is None else scene_seed),
        seed=np.array(seed), policy=np.array(policy), checkpoint=np.array(desc.get("checkpoint", "")),
        checkpoint_sha256=np.array(desc.get("checkpoint_sha256", "")),
    )
    if plot:
        plot_topview(env.scene_model, rec, out_dir / f"topview{tag}.png", f"{label}: {100 * row['success_rate']:.0f}% success")
    return row


def plot_topview(model, rec: dict, path: Path, title: str) -> None:
    """Fig. 4 analogue: obstacles, start, goals and trajectories coloured by outcome."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from xuav_jax.env import OUTCOMES
    from xuav_jax.topview import draw_obstacles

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
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _int_at_least(lo: int, what: str):
    """argparse type: an integer >= ``lo`` (``what`` names it in the error)."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or v < lo:
            raise argparse.ArgumentTypeError(f"expected a {what} integer, got {text!r}")
        return v
    return parse


_positive = _int_at_least(1, "positive")
_non_negative = _int_at_least(0, "non-negative")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m xuav_jax.eval", description=__doc__.split("\n\n")[0].strip("`"))
    p.add_argument("--scene", default="suburban", choices=SCENE_KINDS, help="scene to evaluate on")
    p.add_argument("--episodes", type=_positive, default=100, help="episodes (run in parallel)")
    p.add_argument("--seed", type=_non_negative, default=0, help="goal/heading seed: same seed, same table")
    p.add_argument("--scene-seed", type=_non_negative, default=None,
                   help="evaluate on the layout `python -m xuav_jax.scenes --seed N` makes (default: the committed scene)")
    p.add_argument("--checkpoint", default=None, help=f"policy .msgpack (default: {DEFAULT_POLICY.relative_to(DEFAULT_POLICY.parents[2])})")
    p.add_argument("--policy", default="sac", choices=("sac", "straight"), help="the SAC policy or the fly-straight baseline")
    p.add_argument("--out", default=None, help="output folder (default runs/eval/<scene>)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--devices", type=_positive, default=None, metavar="N",
                   help="split the episodes over N local devices (default: all; same results on any N)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.out) if args.out else Path("runs") / "eval" / (
        args.scene if args.scene_seed is None else f"{args.scene}_seed{args.scene_seed}")
    try:
        from xuav_jax.parallel import DeviceError, device_mesh

        try:
            device_mesh(args.devices, local=True)
        except DeviceError as e:
            raise UsageError(str(e)) from None
        if args.checkpoint and not Path(args.checkpoint).exists():
            raise UsageError(f"checkpoint {args.checkpoint} does not exist")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise UsageError(f"cannot write to {out}: {e.strerror}") from None
        row = evaluate(args.scene, args.episodes, args.seed, args.scene_seed, args.policy, args.checkpoint, out,
                       quiet=args.quiet, devices=args.devices)
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_table([row]))
    print(f"({row['seconds']:.1f} s incl. compilation; wrote {out}/)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
