"""Benchmark the full environment step (physics + depth grid + reward): both cameras, and brute force.

``python -m experiments.bench_env`` (or ``make bench``) times ``jit(vmap(env.step))`` on the
suburban scene at several env counts with each culled depth camera named by ``--cameras``
(``depth.CameraConfig.method``; default ``exact,rays``: the exact cells, then the 60 x 15 ray
camera) side by side, alternating at each env count (``--rounds`` times, each program
compiled once), so that they share the machine's state; ``culled`` in the JSON is the first
camera's.  In the same run (unless ``--no-bruteforce``) it times the same step with
brute-force ``mjx.ray`` over every geom (the ray camera's rays).  Steps run ``--scan`` at a
time under ``lax.scan`` (one dispatch per chunk) with random actions, after a warm-up of three calls.
Writes ``experiments/results/bench_env.json`` (or ``--out``), naming the device and settings.
The script runs unchanged on a GPU; pass larger ``--envs`` there.

``--devices N`` splits every env count over N local devices (``shard_map``, no communication;
default: all of them) and reports total and per-device env-steps/s.  On a CPU, make N host
devices first: ``XLA_FLAGS=--xla_force_host_platform_device_count=2 make bench ARGS="--devices 2"``
(or ``make bench DEVICES=2``).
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
import numpy as np

from xuav_jax import cli, tree
from xuav_jax.files import portable_command
from xuav_jax.parallel import REPLICATED, SPLIT, DataParallel, DeviceError, device_mesh
from xuav_jax.sim import depth
from xuav_jax.sim.env import EnvConfig, make_env

RESULTS = Path(__file__).resolve().parent / "results"
DEFAULT_ENVS = (1, 64, 256, 1024)


def _ints(text: str) -> list[int]:
    try:
        vals = [int(x) for x in text.split(",") if x]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not vals or min(vals) < 1:
        raise argparse.ArgumentTypeError(f"env counts must be positive integers, got {text!r}")
    return vals


def time_step(env, num_envs: int, scan: int, min_seconds: float, seed: int = 0, chunk: int = 0,
              devices: int = 1, cache: dict | None = None) -> dict:
    """env-steps/s of ``jit(vmap(step))`` at ``num_envs``, ``scan`` steps per call.

    ``chunk`` > 0 vmaps that many envs at a time (``lax.map``), which brute force needs to
    fit in memory at large env counts: its rays x geoms intermediates are huge.  ``devices``
    splits the envs over that many local devices (each steps ``num_envs / devices``).
    ``cache`` (a dict) keeps the compiled step and its state between calls with the same env
    and count, so a second round times the warm program without compiling it again.
    """
    key = (id(env), num_envs, scan, seed, chunk, devices)
    if cache is not None and key in cache:
        run, state, key_a, compile_s, dp, local = cache[key]
        return _timed(run, state, key_a, compile_s, dp, local, num_envs, scan, min_seconds, chunk, cache, key)
    from xuav_jax.sim.wrappers import auto_reset

    env = auto_reset(env)  # the step training takes, episode resets included
    dp = DataParallel(device_mesh(devices, local=True))
    if num_envs % dp.size:
        raise DeviceError(f"env count {num_envs} does not split evenly over {dp.size} devices")
    local = num_envs // dp.size
    reset = dp.jit(jax.vmap(env.reset), SPLIT, SPLIT)
    key_a, key_r = jax.random.split(jax.random.PRNGKey(seed))
    state = reset(jax.random.split(key_r, num_envs))

    def body(s, k):
        # the one-device draw, cut per device (cheap next to a step)
        a = dp.own(jax.random.uniform(k, (num_envs, env.action_size), minval=-1.0, maxval=1.0))
        if chunk and chunk < local:
            if local % chunk:
                raise ValueError(f"--bruteforce-chunk {chunk} must divide the env count per device {local}")
            n = local // chunk
            split = jax.tree_util.tree_map(lambda x: x.reshape((n, chunk) + x.shape[1:]), (s, a))
            s = jax.lax.map(lambda sa: jax.vmap(env.step)(*sa), split)
            s = jax.tree_util.tree_map(lambda x: x.reshape((local,) + x.shape[2:]), s)
        else:
            s = jax.vmap(env.step)(s, a)
        return s, dp.psum(s.metrics["overflow"].sum())

    run = dp.jit(lambda s, k: jax.lax.scan(body, s, jax.random.split(k, scan)), (SPLIT, REPLICATED), (SPLIT, REPLICATED))
    t0 = time.perf_counter()
    state, _ = run(state, key_a)
    jax.block_until_ready(state)
    compile_s = time.perf_counter() - t0
    return _timed(run, state, key_a, compile_s, dp, local, num_envs, scan, min_seconds, chunk, cache, key)


def _timed(run, state, key_a, compile_s, dp, local, num_envs, scan, min_seconds, chunk, cache, key) -> dict:
    for i in range(2):  # warm-up: three calls in all (two more on a cached program)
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
    if cache is not None:
        cache[key] = (run, state, jax.random.fold_in(key_a, 7919), compile_s, dp, local)
    steps = calls * scan * num_envs
    out = {"num_envs": num_envs, "vmap_chunk": chunk or num_envs, "env_steps_per_s": steps / elapsed, "timed_env_steps": steps,
           "seconds": elapsed, "first_call_s": compile_s, "culling_overflows": overflow,
           "compilations": run._cache_size()}
    if dp.size > 1:
        out.update(devices=dp.size, envs_per_device=local, vmap_chunk=chunk or local,
                   env_steps_per_s_per_device=out["env_steps_per_s"] / dp.size)
    return out


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.bench_env", description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="suburban", choices=("suburban", "urban"), help="scene to benchmark")
    p.add_argument("--envs", type=_ints, default=None,
                   help="comma-separated env counts (culled; default 1,64,256,1024, those the devices divide)")
    p.add_argument("--bruteforce-envs", type=_ints, default=None,
                   help="comma-separated env counts for the brute-force step (default 1,64,256,1024, those the devices divide)")
    p.add_argument("--scan", type=int, default=10, help="env steps per jitted call")
    p.add_argument("--min-seconds", type=float, default=3.0, help="time each configuration at least this long")
    p.add_argument("--bruteforce-chunk", type=int, default=64,
                   help="brute force vmaps this many envs at a time (memory); 0 = all")
    p.add_argument("--no-bruteforce", action="store_true", help="skip the brute-force comparison")
    p.add_argument("--cameras", default="exact,rays",
                   help="comma-separated camera methods to time side by side (exact, rays); the first is 'culled'")
    p.add_argument("--rounds", type=int, default=1, help="alternate the cameras this many times at each env count")
    p.add_argument("--devices", type=int, default=None, metavar="N",
                   help="split the envs over N local devices (default: all); every env count must be a multiple of N")
    p.add_argument("--out", default=str(RESULTS / "bench_env.json"), help="result JSON path")
    args = p.parse_args(argv)
    if args.scan < 1 or not args.min_seconds >= 0 or args.rounds < 1:
        p.error("--scan and --rounds must be >= 1 and --min-seconds >= 0 (0: one timed call)")
    cameras = [c for c in args.cameras.split(",") if c]
    if not cameras or any(c not in depth.METHODS for c in cameras) or len(set(cameras)) < len(cameras):
        p.error(f"--cameras must name distinct methods among {', '.join(depth.METHODS)}, got {args.cameras!r}")
    try:
        devices = device_mesh(args.devices, local=True).size
    except DeviceError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    default = [n for n in DEFAULT_ENVS if n % devices == 0]
    args.envs = args.envs or default
    args.bruteforce_envs = args.bruteforce_envs or default
    uneven = [n for n in args.envs + ([] if args.no_bruteforce else args.bruteforce_envs) if n % devices]
    if uneven:
        print(f"error: env counts {uneven} do not split evenly over {devices} devices; "
              f"pass --envs (and --bruteforce-envs) multiples of {devices}", file=sys.stderr)
        return 2
    dev = jax.devices()[0]
    device = f"{dev.platform}: {dev.device_kind}" + (f" ({platform.processor() or platform.machine()}, "
                                                     f"{jax.local_device_count()} device(s))")
    base = EnvConfig(scene=args.scene)
    envs = {c: make_env(tree.replace(base, "camera.method", c)) for c in cameras}
    env = envs[cameras[0]]
    cam = env.config.camera
    settings = {"scene": args.scene, "cameras": cameras, "rounds": args.rounds,
                "rays": cam.num_rays, "ray_grid": [cam.rows, cam.cols],
                "col_groups": cam.col_groups, "k_per_type": dict(zip(("box", "capsule", "sphere"), env.tables.k)),
                "obstacle_geoms": int(sum(len(a["pos"]) for a in env.obstacles.values())),
                "k_per_type_by_camera": {c: [int(k) for k in e.tables.k] for c, e in envs.items()},
                "substeps": env.config.substeps, "scan": args.scan, "min_seconds": args.min_seconds,
                "bruteforce_chunk": None if args.no_bruteforce else args.bruteforce_chunk,
                "devices": devices, "jax": jax.__version__}
    print(f"device: {device}\nsettings: {settings}")
    result = {"command": portable_command("experiments.bench_env", sys.argv[1:] if argv is None else argv),
              "device": device, "settings": settings, "culled": [], "cameras": {c: [] for c in cameras}, "bruteforce": []}
    compiled = {}
    for n in args.envs:
        for rnd in range(args.rounds):
            for c in cameras:
                r = time_step(envs[c], n, args.scan, args.min_seconds, devices=devices, cache=compiled)
                r.update(camera=c, round=rnd)
                result["cameras"][c].append(r)
                per = f", {r['env_steps_per_s_per_device']:,.0f} per device" if devices > 1 else ""
                print(f"culled {c:5s} {n:6d} envs: {r['env_steps_per_s']:12,.0f} env-steps/s{per}  "
                      f"(overflows {r['culling_overflows']:.0f}, round {rnd})", flush=True)
    result["culled"] = result["cameras"][cameras[0]]
    result["best_by_camera"] = {c: max(rs, key=lambda r: r["env_steps_per_s"])["env_steps_per_s"]
                                for c, rs in result["cameras"].items()}
    if len(cameras) > 1:  # per env count: the median over rounds of each camera, as a ratio to the first
        med = {c: {n: float(np.median([r["env_steps_per_s"] for r in rs if r["num_envs"] == n])) for n in args.envs}
               for c, rs in result["cameras"].items()}
        result["median_env_steps_per_s"] = {c: {str(n): v for n, v in m.items()} for c, m in med.items()}
        result["ratio_to_first_camera"] = {c: {str(n): med[c][n] / med[cameras[0]][n] for n in args.envs}
                                           for c in cameras[1:]}
        print("median env-steps/s: " + "; ".join(f"{c}: " + ", ".join(f"{n}: {v:,.0f}" for n, v in m.items())
                                                 for c, m in med.items()))
    if not args.no_bruteforce:
        bf = make_env(tree.replace(base, "camera.method", "rays_bruteforce"))
        for n in args.bruteforce_envs:
            r = time_step(bf, n, 1, args.min_seconds, chunk=args.bruteforce_chunk, devices=devices)
            result["bruteforce"].append(r)
            per = f", {r['env_steps_per_s_per_device']:,.0f} per device" if devices > 1 else ""
            print(f"brute force {n:6d} envs: {r['env_steps_per_s']:12,.0f} env-steps/s{per}", flush=True)
    best = max(result["culled"], key=lambda r: r["env_steps_per_s"])
    result["best_culled"] = {"num_envs": best["num_envs"], "env_steps_per_s": best["env_steps_per_s"]}
    if devices > 1:
        result["best_culled"]["env_steps_per_s_per_device"] = best["env_steps_per_s_per_device"]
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
