"""Why a policy hovers until the time limit: what it sees there, measured against what training showed it.

``python -m experiments.stall_cause REC.npz [REC.npz ...] [--json OUT]``

Each recording (``python -m xuav_jax.eval --out DIR``'s ``episodes.npz``) is split into its
time-limited episodes' last 50 steps ("hover") and every step of its successful episodes
("flight").  For both it reports, under the policy's own observation normaliser (the running
mean and standard deviation of everything training showed it, floored at ``sac.obs_std_min``):

* the depth inputs' z-scores ``(x - mean) / std``: the largest of a step's 25 cells and how many
  cells lie more than 3 standard deviations out, i.e. how far outside its training data the
  network is asked to act;
* which grid columns hold an obstacle in every row (a wall taller than the view: the tall
  buildings of urban, which suburban training offers rarely);
* the speed flown and the reward a hover step earns at that distance: eq. (3) pays
  ``alpha1 (delta d_prev - d_now) / d0``, zero while hovering when ``delta = 1`` (the paper
  leaves delta open), ``-alpha1 (1 - delta) d / d0`` otherwise.

A stall caused by unfamiliar inputs shows hover steps far more standard deviations out than
flight steps.  Writes the same as JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import zipfile
from pathlib import Path

import numpy as np

from xuav_jax import cli
from xuav_jax.sac.checkpoint import load_policy_params
from xuav_jax.sim import features
from xuav_jax.sim.env import SUCCESS, TIME_LIMIT
from xuav_jax.sim.reward import RewardConfig

HOVER_STEPS = 50


def _steps(d, episodes, last: int | None) -> np.ndarray:
    """Observations ``(N, F)`` of ``episodes``: their last ``last`` steps, or every step."""
    rows = []
    for ep in episodes:
        n = int(d["length"][ep])
        rows.append(d["obs"][max(0, n - last) if last else 0:n, ep])
    return np.concatenate(rows) if rows else np.zeros((0, d["obs"].shape[-1]), np.float32)


def _stats(obs: np.ndarray, mean: np.ndarray, std: np.ndarray, delta: float, reward: RewardConfig) -> dict:
    depth = obs[:, : features.NUM_DEPTH]
    z = (depth - mean[: features.NUM_DEPTH]) / std[: features.NUM_DEPTH]
    grid = depth.reshape(-1, features.GRID_ROWS, features.GRID_COLS)
    full_columns = (grid > 0).all(axis=1).sum(axis=1)  # columns with an obstacle in every row
    distance = obs[:, features.IDX_DISTANCE] * features.GOAL_DISTANCE
    speed = obs[:, features.IDX_VELOCITY] * features.V_MAX
    return {
        "steps": int(len(obs)),
        "max_depth_z_median": float(np.median(z.max(axis=1))) if len(obs) else None,
        "cells_beyond_3_std_mean": float((z > 3).sum(axis=1).mean()) if len(obs) else None,
        "share_with_a_cell_beyond_5_std": float(((z > 5).any(axis=1)).mean()) if len(obs) else None,
        "full_height_columns_mean": float(full_columns.mean()) if len(obs) else None,
        "speed_m_s_mean": float(speed.mean()) if len(obs) else None,
        "goal_distance_m_median": float(np.median(distance)) if len(obs) else None,
        "hover_step_reward_eq3_mean": float((-reward.alpha1 * (1 - delta) * distance / features.GOAL_DISTANCE).mean())
        if len(obs) else None,
    }


def analyse(path: Path) -> dict:
    d = np.load(path, allow_pickle=False)
    policy = str(d["checkpoint"])
    params, card = load_policy_params(policy)
    mean, std = np.asarray(params["obs_mean"], np.float64), np.asarray(params["obs_std"], np.float64)
    delta = float(card.get("config", {}).get("env", {}).get("reward", {}).get("delta", 1.0))
    reward = RewardConfig()
    hover = np.nonzero(d["outcome"] == TIME_LIMIT)[0]
    flight = np.nonzero(d["outcome"] == SUCCESS)[0]
    return {"recording": str(path), "policy": policy, "delta": delta, "episodes": int(len(d["outcome"])),
            "time_limits": int(len(hover)), "successes": int(len(flight)),
            "hover": _stats(_steps(d, hover, HOVER_STEPS), mean, std, delta, reward),
            "flight": _stats(_steps(d, flight, None), mean, std, delta, reward)}


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.stall_cause", description=__doc__.split("\n\n")[0])
    p.add_argument("recordings", nargs="+", help="episodes.npz files written by python -m xuav_jax.eval")
    p.add_argument("--json", default=None, help="also write the rows as JSON here")
    args = p.parse_args(argv)
    rows = []
    for rec in args.recordings:
        try:
            rows.append(analyse(Path(rec)))
        except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
            print(f"error: {rec} is not an evaluation recording of a SAC policy ({e})", file=sys.stderr)
            return 2
    for r in rows:
        print(f"{r['recording']}: {r['time_limits']} time limits, {r['successes']} successes of {r['episodes']} "
              f"(policy {r['policy']}, delta {r['delta']})")
        for part in ("hover", "flight"):
            s = r[part]
            if s["steps"]:
                print(f"  {part:6s} {s['steps']:6d} steps: max depth z {s['max_depth_z_median']:.1f} (median), "
                      f"{s['cells_beyond_3_std_mean']:.1f} cells > 3 std, {100 * s['share_with_a_cell_beyond_5_std']:.0f}% with a cell > 5 std, "
                      f"{s['full_height_columns_mean']:.1f} full-height columns, {s['speed_m_s_mean']:.1f} m/s, "
                      f"goal {s['goal_distance_m_median']:.0f} m, a hover step pays {s['hover_step_reward_eq3_mean']:+.3f} (eq. 3)")
    if args.json:
        Path(args.json).write_text(json.dumps({"command": "python -m experiments.stall_cause " + " ".join(argv or sys.argv[1:]),
                                               "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
