"""Depth fidelity (issue 15): the 5x5 closest-depth grid against a dense ``mujoco.mj_multiRay`` camera.

``python -m experiments.depth_fidelity`` flies the shipped policy in each scene, samples
``--poses`` poses per scene from the recorded flights (every step of every episode, the crash
and goal poses included), and computes at each pose the 25 closest planar depths three ways:

* ``reference``: ``mujoco.mj_multiRay`` (float64) at the pixel centres of a ``--ref`` ray image
  (default 720 x 180, the ray camera's geometry: equiangular columns, pinhole rows), the
  minimum over each cell's rays;
* ``exact``: ``depth.grid_features`` with ``method='exact'`` (the env's default camera);
* ``rays``: the same with ``method='rays'`` (60 x 15 rays, the camera before issue 15).

For each camera it reports the share of cells within 0.1 m of the reference (vacant = vacant
counts as agreement), obstacles the reference sees within 10 m that the camera reads vacant,
and the issue's figures (occupied reference cells where the reference is >= 0.5 m closer, or
where the camera reads vacant).  The exact depth is a minimum over every point of the cell, so
it can never be deeper than a reference ray (checked: ``deeper_than_reference``); where it is
nearer than the reference by more than 0.1 m the dense rays missed something, and
``--witness`` verifies each such cell by zooming in with the exact function itself (4 levels
of 8 x 8 sub-cells, each time the one holding the minimum) and casting 45 x 45 ``mj_multiRay``
rays over the last sub-cell (about 0.006 deg wide) and its neighbours within the cell: a witness ray that hits at the exact depth
shows the obstacle is really there.  The same cells are also re-cast with a ``--finer`` times
finer ray image (default 5, odd, so the reference's rays are among the finer ones), which is
independent of the exact camera: with it the comparison holds against a 3600 x 900 camera in
every cell, since elsewhere exact <= any ray <= the 720 x 180 depth <= exact + 0.1 m already.
Both cameras are also compared with the *refined* reference: the dense one lowered, in the witnessed cells, to the witness rays' hit
(still mj_multiRay hits inside the cell, widened by the exact camera's 1e-5 slope tolerance,
so still an upper bound on that cell's minimum).

Writes ``experiments/results/depth_fidelity.json`` (or ``--out``) with the command.  Run it with
``nice``: the reference casts 130k rays per pose (about 1 s per suburban pose on one core).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"

from xuav_jax.files import portable_command  # noqa: E402
from tests.depth_reference import DenseReference, camera_world, compare, feature_depths, witness  # noqa: E402,F401


def flight_poses(env, episodes: int, poses: int, seed: int):
    """``poses`` (xy (P, 2), yaw (P,)) drawn from ``episodes`` flights of the shipped policy."""
    from xuav_jax.flight.policy import load as load_policy_fn
    from xuav_jax.sim.rollout import outcome_counts, run_episodes

    policy, _ = load_policy_fn("sac", None)
    rec = run_episodes(env, policy, episodes, seed=seed, record=True)
    t, e = np.nonzero(np.arange(rec["xy"].shape[0])[:, None] <= rec["length"][None, :])
    if len(t) < poses:
        raise SystemExit(f"error: the flights hold {len(t)} poses, fewer than --poses {poses}; pass more --episodes")
    pick = np.random.default_rng(seed).choice(len(t), poses, replace=False)
    return (rec["xy"][t[pick], e[pick]].astype(np.float64), rec["yaw"][t[pick], e[pick]].astype(np.float64),
            {"episodes": episodes, "recorded_poses": int(len(t)), "outcomes": outcome_counts(rec["outcome"])})


def run_scene(scene: str, args) -> dict:
    import jax
    import jax.numpy as jnp

    from xuav_jax.sim import depth
    from xuav_jax.sim.env import make_env

    t0 = time.perf_counter()
    env = make_env(scene)  # the exact camera (the default)
    cfg = env.config.camera
    cams = {"exact": dataclasses.replace(cfg, method="exact"), "rays": dataclasses.replace(cfg, method="rays")}
    xy, yaw, flights = flight_poses(env, args.episodes, args.poses, args.seed)
    print(f"{scene}: {len(xy)} poses from {flights['recorded_poses']} recorded ({flights['outcomes']}); "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    grids, overflow = {}, {}
    for name, c in cams.items():
        f = jax.jit(jax.vmap(lambda p, y, c=c: depth.grid_features(env.tables, p, y, c)))
        g, ov = f(jnp.asarray(xy, jnp.float32), jnp.asarray(yaw, jnp.float32))
        grids[name], overflow[name] = feature_depths(np.asarray(g), cfg.depth_range), int(np.asarray(ov).sum())
    ref = DenseReference(env.scene_model, cfg, args.ref_rows, args.ref_cols)
    cache = Path(args.cache) / f"depth_fidelity_{scene}_{args.poses}_{args.seed}_{args.ref_cols}x{args.ref_rows}.npz" \
        if args.cache else None
    if cache is not None and cache.exists() and np.array_equal(np.load(cache)["xy"], xy):
        dense = np.load(cache)["dense"]
    else:
        t1 = time.perf_counter()
        dense = np.empty((len(xy), 25))
        for k in range(len(xy)):
            dense[k] = ref.cells(xy[k], yaw[k])
            if (k + 1) % 100 == 0:
                print(f"  reference {k + 1}/{len(xy)} ({(time.perf_counter() - t1) / (k + 1):.2f} s/pose)", flush=True)
        if cache is not None:
            cache.parent.mkdir(parents=True, exist_ok=True)
            np.savez(cache, xy=xy, yaw=yaw, dense=dense)
    out = {"poses": len(xy), "flights": flights, "culling_overflows": overflow,
           "cameras": {name: compare(g, dense, depth_range=cfg.depth_range) for name, g in grids.items()}}
    if args.witness:
        window = jax.jit(lambda p, y, u, w: depth.exact_depth_window(env.tables, p, y, cams["exact"], u, w))
        ex = grids["exact"]
        odd = np.isfinite(ex) & (~np.isfinite(dense) | (ex < dense - 0.1))
        rows, refined, finer_ref = [], dense.copy(), dense.copy()
        for k, c in zip(*np.nonzero(odd)):
            sub, hit = witness(ref, window, cams["exact"], xy[k], yaw[k], int(c))
            finer = ref.cell_at(xy[k], yaw[k], int(c), args.finer)
            rows.append((float(ex[k, c]), sub, hit, finer))
            refined[k, c] = min(refined[k, c], hit)
            finer_ref[k, c] = min(finer_ref[k, c], finer)
        r = np.asarray(rows).reshape(-1, 4)
        err = np.abs(r[:, 2] - r[:, 0]) if len(r) else np.zeros(0)
        gap_finer = np.where(np.isfinite(r[:, 3]), r[:, 3] - r[:, 0], np.inf) if len(r) else np.zeros(0)
        out["witness"] = {
            "cells": len(r),
            "what": "exact cells nearer than the reference by > 0.1 m (or occupied where it is vacant): zoomed 4 x 8x8 "
                    "with the exact function, then 45x45 mj_multiRay rays over the last sub-cell and its 8 neighbours within the "
                    "cell (widened by the exact camera's 1e-5 slope tolerance)",
            "sub_cell_equals_cell_m_max": float(np.abs(r[:, 1] - r[:, 0]).max()) if len(r) else 0.0,
            "witness_ray_abs_error_m": {"max": float(err.max()), "median": float(np.median(err))} if len(r) else {},
            "witness_within_0.01m": int((err <= 0.01).sum()),
            "witness_missed": int((~np.isfinite(r[:, 2])).sum()) if len(r) else 0,
            f"finer_reference_{args.finer}x": {
                "what": f"the same cells re-cast with a {args.finer}x finer ray image there "
                        f"({args.finer * args.ref_cols} x {args.finer * args.ref_rows} equivalent), independent of the exact camera",
                "within_0.1m_of_exact": int((gap_finer <= 0.1).sum()),
                "gap_m_median": float(np.median(gap_finer)) if len(r) else 0.0,
                "vacant": int((~np.isfinite(gap_finer)).sum()),
            },
        }
        out["refined_reference"] = ("the dense reference with each witnessed cell lowered to its witness rays' closest hit "
                                    "(every value still an mj_multiRay hit inside the cell widened by the exact camera's 1e-5 "
                                    "slope tolerance, so an upper bound on that cell's minimum; hence a few witness hits lie up "
                                    "to millimetres below the exact depth: deeper_than_reference_cells)")
        out["cameras_vs_refined_reference"] = {name: compare(g, refined, depth_range=cfg.depth_range) for name, g in grids.items()}
        out["finer_reference"] = (f"the dense reference re-cast {args.finer}x finer in the exact camera's disagreeing cells "
                                  f"({args.finer * args.ref_cols} x {args.finer * args.ref_rows} equivalent; elsewhere the "
                                  "exact camera already lies within 0.1 m below every ray)")
        out["exact_vs_finer_reference"] = compare(grids["exact"], finer_ref, depth_range=cfg.depth_range)
    print(f"{scene}: " + json.dumps(out["cameras"], indent=1) + (f"\nwitness: {out.get('witness')}" if args.witness else ""),
          flush=True)
    out["seconds"] = time.perf_counter() - t0
    return out


def main(argv=None) -> int:
    from xuav_jax.cli import OneLineParser

    p = OneLineParser(prog="python -m experiments.depth_fidelity", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", default="suburban,urban", help="comma-separated scenes")
    p.add_argument("--poses", type=int, default=1000, help="poses per scene, drawn from the recorded flights")
    p.add_argument("--episodes", type=int, default=32, help="flights per scene (shipped policy)")
    p.add_argument("--ref", default="720x180", help="reference ray image, COLSxROWS (each a multiple of 5)")
    p.add_argument("--seed", type=int, default=0, help="flight and pose-draw seed")
    p.add_argument("--witness", action="store_true", help="verify the exact cells the reference misses (zoom + rays)")
    p.add_argument("--finer", type=int, default=5,
                   help="with --witness: re-cast those cells this many times finer (odd: the reference's rays stay among them)")
    p.add_argument("--cache", default=None, help="folder for the reference depths (re-runs skip the ray casting)")
    p.add_argument("--out", default=str(RESULTS / "depth_fidelity.json"), help="result JSON path")
    args = p.parse_args(argv)
    try:
        args.ref_cols, args.ref_rows = (int(x) for x in args.ref.lower().split("x"))
    except ValueError:
        p.error(f"--ref must be COLSxROWS, e.g. 720x180, got {args.ref!r}")
    if args.ref_cols % 5 or args.ref_rows % 5 or min(args.ref_cols, args.ref_rows) < 5:
        p.error("--ref columns and rows must be positive multiples of 5")
    if args.poses < 1 or args.episodes < 1 or args.finer < 1:
        p.error("--poses, --episodes and --finer must be >= 1")
    scenes = [s for s in args.scenes.split(",") if s]
    result = {"command": portable_command("experiments.depth_fidelity", sys.argv[1:] if argv is None else argv),
              "reference": f"mujoco.mj_multiRay, {args.ref_cols} x {args.ref_rows} rays at pixel centres, float64",
              "agreement": "a cell agrees when both are vacant or both occupied within 0.1 m",
              "scenes": {}}
    for scene in scenes:
        result["scenes"][scene] = run_scene(scene, args)
    def pooled(rows: list[dict]) -> dict:  # over every scene's cells
        cells = sum(r["cells"] for r in rows)
        return {"within_0.1m": sum(r["within_0.1m_of_reference"] * r["cells"] for r in rows) / cells,
                "within_0.1m_as_features": sum(r["within_0.1m_as_features"] * r["cells"] for r in rows) / cells,
                "missed_within_10m": sum(r["missed_within_10m"] for r in rows),
                "deeper_than_reference_cells": sum(r["deeper_than_reference_cells"] for r in rows)}

    result["all_scenes"] = {}
    for name in ("exact", "rays"):
        row = {"poses": sum(result["scenes"][s]["poses"] for s in scenes),
               "vs_reference": pooled([result["scenes"][s]["cameras"][name] for s in scenes])}
        if args.witness:
            row["vs_refined_reference"] = pooled([result["scenes"][s]["cameras_vs_refined_reference"][name] for s in scenes])
            if name == "exact":
                row["vs_finer_reference"] = pooled([result["scenes"][s]["exact_vs_finer_reference"] for s in scenes])
        result["all_scenes"][name] = row
    print(json.dumps(result["all_scenes"], indent=1))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
