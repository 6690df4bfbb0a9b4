"""Benchmark the full environment step (physics + depth grid + reward), culled vs brute force.

``python -m experiments.bench_env`` (or ``make bench``) times ``jit(vmap(env.step))`` on the
suburban scene at several env counts with the culled depth camera and, in the same run, the
same step with brute-force ``mjx.ray`` over every geom.  Steps run ``--scan`` at a time under
``lax.scan`` (one dispatch per chunk) with random actions, after a warm-up of three calls.
Writes ``experiments/results/bench_env.json`` (or ``--out``), naming the device and settings.
The script runs unchanged on a GPU; pass larger ``--envs`` there.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from xuav_jax.env import make_env

RESULTS = Path(__file__).resolve().parent / "results"


def _ints(text: str) -> list[int]:
    try:
        vals = [int(x) for x in text.split(",") if x]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not vals or min(vals) < 1:
        raise argparse.ArgumentTypeError(f"env counts must be positive integers, got {text!r}")
    return vals


def time_step(env, num_envs: int, scan: int, min_seconds: float, seed: int = 0, chunk: int = 0) -> dict:
    """env-steps/s of ``jit(vmap(step))`` at ``num_envs``, ``scan`` steps per call.

    ``chunk`` > 0 vmaps that many envs at a time (``lax.map``), which brute force needs to
    fit in memory at large env counts: its rays x geoms intermediates are huge.
    """
    reset = jax.jit(jax.vmap(env.reset))
    key_a, key_r = jax.random.split(jax.random.PRNGKey(seed))
    state = reset(jax.random.split(key_r, num_envs))

    def body(s, k):
        a = jax.random.uniform(k, (num_envs, env.action_size), minval=-1.0, maxval=1.0)
        if chunk and chunk < num_envs:
            if num_envs % chunk:
                raise ValueError(f"--bruteforce-chunk {chunk} must divide the env count {num_envs}")
            n = num_envs // chunk
            split = jax.tree_util.tree_map(lambda x: x.reshape((n, chunk) + x.shape[1:]), (s, a))
            s = jax.lax.map(lambda sa: jax.vmap(env.step)(*sa), split)
            s = jax.tree_util.tree_map(lambda x: x.reshape((num_envs,) + x.shape[2:]), s)
        else:
            s = jax.vmap(env.step)(s, a)
        return s, s.metrics["overflow"].sum()

    run = jax.jit(lambda s, k: jax.lax.scan(body, s, jax.random.split(k, scan)))
    t0 = time.perf_counter()
    state, _ = run(state, key_a)
    jax.block_until_ready(state)
    compile_s = time.perf_counter() - t0
    for i in range(2):  # warm-up: three calls in all
        state, _ = run(state, jax.random.fold_in(key_a, i))
    jax.block_until_ready(state)
    calls, overflow, t0 = 0, 0.0, time.perf_counter()
    while True:
        state, ov = run(state, jax.random.fold_in(key_a, 100 + calls))
        jax.block_until_ready(state)
        overflow += float(ov.sum())
        calls += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= min_seconds or (calls >= 2 and elapsed * (calls + 1) / calls > 4 * min_seconds):
            break
    steps = calls * scan * num_envs
    return {"num_envs": num_envs, "vmap_chunk": chunk or num_envs, "env_steps_per_s": steps / elapsed, "timed_env_steps": steps,
            "seconds": elapsed, "first_call_s": compile_s, "culling_overflows": overflow,
            "compilations": run._cache_size()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.bench_env", description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="suburban", choices=("suburban", "urban"), help="scene to benchmark")
    p.add_argument("--envs", type=_ints, default=[1, 64, 256, 1024], help="comma-separated env counts (culled)")
    p.add_argument("--bruteforce-envs", type=_ints, default=[1, 64, 256, 1024],
                   help="comma-separated env counts for the brute-force step")
    p.add_argument("--scan", type=int, default=10, help="env steps per jitted call")
    p.add_argument("--min-seconds", type=float, default=3.0, help="time each configuration at least this long")
    p.add_argument("--bruteforce-chunk", type=int, default=64,
                   help="brute force vmaps this many envs at a time (memory); 0 = all")
    p.add_argument("--no-bruteforce", action="store_true", help="skip the brute-force comparison")
    p.add_argument("--out", default=str(RESULTS / "bench_env.json"), help="result JSON path")
    args = p.parse_args(argv)
    if args.scan < 1 or args.min_seconds <= 0:
        p.error("--scan must be >= 1 and --min-seconds > 0")
    dev = jax.devices()[0]
    device = f"{dev.platform}: {dev.device_kind}" + (f" ({platform.processor() or platform.machine()}, "
                                                     f"{jax.local_device_count()} device(s))")
    env = make_env(args.scene)
    cam = env.config.camera
    settings = {"scene": args.scene, "rays": cam.num_rays, "ray_grid": [cam.rows, cam.cols],
                "col_groups": cam.col_groups, "k_per_type": dict(zip(("box", "capsule", "sphere"), env.tables.k)),
                "obstacle_geoms": int(sum(len(a["pos"]) for a in env._arrays.values())),
                "substeps": env.config.substeps, "scan": args.scan, "jax": jax.__version__}
    print(f"device: {device}\nsettings: {settings}")
    result = {"command": "python -m experiments.bench_env " + " ".join(argv if argv is not None else sys.argv[1:]),
              "device": device, "settings": settings, "culled": [], "bruteforce": []}
    for n in args.envs:
        r = time_step(env, n, args.scan, args.min_seconds)
        result["culled"].append(r)
        print(f"culled      {n:6d} envs: {r['env_steps_per_s']:12,.0f} env-steps/s  (overflows {r['culling_overflows']:.0f})", flush=True)
    if not args.no_bruteforce:
        bf = make_env(args.scene, depth_mode="bruteforce")
        for n in args.bruteforce_envs:
            r = time_step(bf, n, 1, args.min_seconds, chunk=args.bruteforce_chunk)
            result["bruteforce"].append(r)
            print(f"brute force {n:6d} envs: {r['env_steps_per_s']:12,.0f} env-steps/s", flush=True)
    best = max(result["culled"], key=lambda r: r["env_steps_per_s"])
    result["best_culled"] = {"num_envs": best["num_envs"], "env_steps_per_s": best["env_steps_per_s"]}
    if result["bruteforce"]:
        bf_by_n = {r["num_envs"]: r["env_steps_per_s"] for r in result["bruteforce"]}
        result["speedup_same_envs"] = {str(r["num_envs"]): r["env_steps_per_s"] / bf_by_n[r["num_envs"]]
                                       for r in result["culled"] if r["num_envs"] in bf_by_n}
        best_bf = max(bf_by_n.values())
        result["speedup_best_vs_best"] = best["env_steps_per_s"] / best_bf
        print("speed-up at equal env counts: " + ", ".join(f"{k}: {v:.0f}x" for k, v in result["speedup_same_envs"].items()))
        print(f"best culled vs best brute force: {result['speedup_best_vs_best']:.0f}x")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
