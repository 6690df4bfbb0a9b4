"""Why a flight timed out: the policy's action at its last step, and with parts of what it saw changed.

``python -m experiments.stall_probe runs/eval/urban/episodes.npz [--policies a.msgpack,b.msgpack]``
reads a recording of ``python -m xuav_jax.eval`` and, for each time-limited episode, takes the
observation of its last step and prints the deterministic action (velocity, yaw rate in
[-1, 1]; velocity -1 = hover) of each policy for that observation and for counterfactual
copies of it:

* ``upper_rows_vacant``: depth rows 1-3 (what lies at or above flight altitude) set vacant, so
  a full-height wall looks like a house below the UAV;
* ``all_vacant``: every depth cell vacant;
* ``goal_ahead``: relative yaw 0;
* ``moving_4m_s``: planar velocity 4 m/s;
* ``goal_36m``: the goal 36 m away instead of where it is.

A stall that the upper rows cause hovers (velocity near -1) in ``base`` and flies (velocity
> 0) in ``upper_rows_vacant``.  ``--json`` writes the same as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import zipfile
from pathlib import Path

import numpy as np

from xuav_jax import cli


def _counterfactuals(obs: np.ndarray) -> dict[str, np.ndarray]:
    from xuav_jax.sim import features

    out = {"base": obs.copy()}
    o = obs.copy()
    o[: 3 * features.GRID_COLS] = 0.0
    out["upper_rows_vacant"] = o
    o = obs.copy()
    o[: features.NUM_DEPTH] = 0.0
    out["all_vacant"] = o
    o = obs.copy()
    o[features.IDX_RELATIVE_YAW] = 0.0
    out["goal_ahead"] = o
    o = obs.copy()
    o[features.IDX_VELOCITY] = 4.0 / features.V_MAX
    out["moving_4m_s"] = o
    o = obs.copy()
    o[features.IDX_DISTANCE] = 36.0 / features.GOAL_DISTANCE
    out["goal_36m"] = o
    return out


def probe(recording: Path, policies: list[str]) -> list[dict]:
    """One dict per time-limited episode: where it ended and each policy's actions."""
    import jax
    import jax.numpy as jnp

    from xuav_jax.flight.policy import load as load_policy_fn
    from xuav_jax.sim import features
    from xuav_jax.sim.env import TIME_LIMIT

    d = np.load(recording, allow_pickle=False)
    fns = {p: jax.jit(load_policy_fn("sac", p)[0]) for p in policies}
    rows = []
    for ep in np.nonzero(d["outcome"] == TIME_LIMIT)[0]:
        n = int(d["length"][ep])
        obs = d["obs"][n - 1, ep]
        last = slice(max(0, n - 100), n)
        speed = d["obs"][last, ep, features.IDX_VELOCITY] * features.V_MAX
        cf = _counterfactuals(obs)
        batch = jnp.asarray(np.stack(list(cf.values())), jnp.float32)
        actions = {p: dict(zip(cf, np.asarray(f(batch), np.float64).round(2).tolist())) for p, f in fns.items()}
        rows.append({
            "episode": int(ep),
            "goal_distance_m": round(float(np.linalg.norm(d["goal"][ep] - d["xy"][n - 1, ep])), 2),
            "mean_speed_last_100_steps_m_s": round(float(speed.mean()), 2),
            "relative_yaw_deg": round(float(obs[features.IDX_RELATIVE_YAW] * 180.0), 1),
            "depth_grid": obs[: features.NUM_DEPTH].reshape(features.GRID_ROWS, features.GRID_COLS).astype(np.float64).round(2).tolist(),
            "actions": actions,
        })
    return rows


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.stall_probe", description=__doc__.split("\n\n")[0])
    p.add_argument("recording", help="episodes.npz written by python -m xuav_jax.eval")
    p.add_argument("--policies", default=None, help="comma-separated policy files (default: the recording's own)")
    p.add_argument("--json", default=None, help="also write the rows as JSON here")
    args = p.parse_args(argv)
    path = Path(args.recording)
    if not path.is_file():
        print(f"error: no such recording: {path}", file=sys.stderr)
        return 2
    try:
        policies = [x for x in args.policies.split(",") if x] if args.policies else [str(np.load(path, allow_pickle=False)["checkpoint"])]
    except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
        print(f"error: {path} is not an evaluation recording ({e})", file=sys.stderr)
        return 2
    missing = [x for x in policies if not Path(x).is_file()]
    if not policies or missing:
        print(f"error: no such policy file: {', '.join(missing) or '(none given)'}", file=sys.stderr)
        return 2
    try:
        rows = probe(path, policies)
    except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
        print(f"error: {path} is not an evaluation recording ({e})", file=sys.stderr)
        return 2
    for r in rows:
        print(f"episode {r['episode']:3d}: goal {r['goal_distance_m']:.1f} m at {r['relative_yaw_deg']:+.0f} deg, "
              f"{r['mean_speed_last_100_steps_m_s']:.2f} m/s over the last 100 steps")
        for pol, acts in r["actions"].items():
            print(f"  {pol}: " + "; ".join(f"{k} {v[0]:+.2f} {v[1]:+.2f}" for k, v in acts.items()))
    print(f"{len(rows)} time-limited episodes")
    if args.json:
        Path(args.json).write_text(json.dumps({"recording": str(path), "policies": policies, "episodes": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
