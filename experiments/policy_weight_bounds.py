"""How large a trained policy's numbers get: every version of every policy file in this
repository's git history, the largest |weight| and |bias|, the normaliser's mean and scale.

    python -m experiments.policy_weight_bounds   # writes experiments/results/policy_weight_bounds.json

The load check's bounds (:data:`xuav_jax.sac.checkpoint.MAX_WEIGHT`, ``MAX_OBS_STD``) are set
orders of magnitude above what this finds, so no trained policy is refused, and below where
float32 activations of a 256-wide network overflow.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
from flax import serialization

from xuav_jax.files import atomic_write_bytes

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "experiments" / "results" / "policy_weight_bounds.json"


def _git(*args: str) -> bytes:
    return subprocess.run(["git", *args], cwd=REPO, capture_output=True, check=True).stdout


def versions() -> list[tuple[str, str]]:
    """``(commit, path)`` of every committed version of every ``*.msgpack`` policy file."""
    paths = sorted({p for p in _git("log", "--all", "--name-only", "--format=").decode().split() if p.endswith(".msgpack")})
    out = []
    for path in paths:
        for commit in _git("log", "--all", "--format=%H", "--", path).decode().split():
            out.append((commit, path))
    return out


def stats(data: bytes) -> dict | None:
    """The extremes of one policy file's numbers (None for a file that is no policy)."""
    try:
        content = serialization.msgpack_restore(data)
        params = content["params"]
    except Exception:
        return None
    actor = [np.asarray(x, np.float64) for x in _leaves(params["actor"])]
    std, mean = np.asarray(params["obs_std"], np.float64), np.asarray(params["obs_mean"], np.float64)
    return {"max_abs_actor": float(max(np.abs(a).max() for a in actor)), "max_abs_obs_mean": float(np.abs(mean).max()),
            "min_obs_std": float(std.min()), "max_obs_std": float(std.max())}


def _leaves(tree) -> list:
    if isinstance(tree, dict):
        return [x for v in tree.values() for x in _leaves(v)]
    return [tree]


def main() -> dict:
    rows = []
    for commit, path in versions():
        try:
            data = _git("show", f"{commit}:{path}")
        except subprocess.CalledProcessError:
            continue  # the commit deleted it
        s = stats(data)
        if s is not None:
            rows.append({"commit": commit[:12], "path": path, **s})
    unique = {json.dumps({k: v for k, v in r.items() if k != "commit"}, sort_keys=True) for r in rows}
    result = {"command": "python -m experiments.policy_weight_bounds", "policy_versions": len(rows), "distinct": len(unique),
              "max_abs_actor": max(r["max_abs_actor"] for r in rows), "max_abs_obs_mean": max(r["max_abs_obs_mean"] for r in rows),
              "min_obs_std": min(r["min_obs_std"] for r in rows), "max_obs_std": max(r["max_obs_std"] for r in rows),
              "rows": rows}
    atomic_write_bytes(OUT, (json.dumps(result, indent=1) + "\n").encode())
    return result


if __name__ == "__main__":
    r = main()
    print({k: v for k, v in r.items() if k != "rows"})
