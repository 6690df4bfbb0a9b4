"""What the policy hit: one line per crashed episode of an evaluation recording.

``python -m experiments.crash_report runs/eval/suburban_seed2/episodes.npz`` reads a
recording of ``python -m xuav_jax.eval`` (its scene and layout seed are inside), and for each
crash prints the obstacle nearest the UAV one step before it (primitive type, its bearing
from the heading, positive = left, and the surface distance), the UAV's speed and yaw rate,
and the largest depth feature of the last 10 steps (how close the obstacle had been seen).
``--json`` writes the same as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from xuav_jax import cli


def crashes(recording: Path, env=None) -> list[dict]:
    """One dict per crashed episode of ``recording`` (``env``: its scene's env, default: made from the recording)."""
    import jax
    import jax.numpy as jnp

    from xuav_jax.flight import recording as recordings
    from xuav_jax.sim import depth, features
    from xuav_jax.sim.env import CRASH, EnvConfig, make_env

    d = recordings.read(recording)
    seed = int(d.get("scene_seed", -1))
    env = env or make_env(EnvConfig(scene=str(d.get("scene", "suburban")), scene_seed=None if seed < 0 else seed))
    nearest = jax.jit(lambda p: depth.nearest_geom(env.tables, p))
    where = {int(g): (kind, a["pos"][i]) for kind, a in env.obstacles.items() for i, g in enumerate(a["geom_id"])}
    out = []
    for ep in np.nonzero(d["outcome"] == CRASH)[0]:
        n = int(d["length"][ep])  # xy[n] already holds the next episode's start
        xy, yaw = d["xy"][n - 1, ep], float(d["yaw"][n - 1, ep])
        sd, geom = nearest(jnp.asarray([xy[0], xy[1], 20.0], jnp.float32))
        sd = float(sd)
        kind, pos = where[int(geom)]
        bearing = (math.degrees(math.atan2(pos[1] - xy[1], pos[0] - xy[0]) - yaw) + 180.0) % 360.0 - 180.0
        obs = d["obs"][n - 1, ep]
        names = features.FEATURE_NAMES
        out.append({"episode": int(ep), "step": n, "obstacle": kind, "bearing_deg": round(bearing, 1),
                    "surface_distance_m": round(sd, 2),
                    "speed_m_s": round(float(obs[names.index("Velocity")]) * features.V_MAX, 2),
                    "yaw_rate_deg_s": round(float(np.degrees(obs[names.index("Yaw Rate")] * features.OMEGA_MAX)), 1),
                    "max_depth_feature_last10": round(float(d["obs"][max(0, n - 10):n, ep, :25].max()), 3),
                    "goal_distance_m": round(float(np.linalg.norm(d["goal"][ep] - xy)), 1)})
    return out


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.crash_report", description=__doc__.split("\n\n")[0])
    p.add_argument("recording", help="episodes.npz written by python -m xuav_jax.eval")
    p.add_argument("--json", default=None, help="also write the lines as JSON here")
    args = p.parse_args(argv)
    from xuav_jax.flight.recording import RecordingError

    path = Path(args.recording)
    try:
        rows = crashes(path)
    except RecordingError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for r in rows:
        print(f"episode {r['episode']:3d} step {r['step']:3d}: {r['obstacle']:7s} at {r['bearing_deg']:6.1f} deg, "
              f"{r['surface_distance_m']:.2f} m; {r['speed_m_s']:.1f} m/s, yaw rate {r['yaw_rate_deg_s']:6.1f} deg/s; "
              f"seen at feature {r['max_depth_feature_last10']:.2f}; goal {r['goal_distance_m']:.0f} m away")
    print(f"{len(rows)} crashes")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
