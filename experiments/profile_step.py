"""Where the env step's time goes: its parts timed alone, and the device's kernels.

``python -m experiments.profile_step --envs 4096,65536`` times, at each env count, under
``jit(vmap)`` and ``lax.scan`` as ``bench_env`` does (random poses and actions, three warm-up
calls first):

* ``full``: the whole ``env.step`` (physics, depth grid, obstacle distance, reward, reset),
  timed by :func:`experiments.bench_env.time_step` (the program ``bench_env`` times, one device);
* ``physics``: the ``substeps`` MJX steps of one control step alone;
* ``depth``: the culled depth grid alone (``depth.grid_features``: cull + the camera's depth +
  grid), with each ``--selection`` mode, for the ``--camera`` method (default ``exact``);
* ``cull``: the culling alone (view test + selection);
* ``nearest_obstacle``: the eq. (5) distance alone.

``--trace`` also records a ``jax.profiler`` trace of the full step at the largest env count
and reports the device's kernels by total time (the top ``--top``), so the expensive fusions
can be named without TensorBoard.  Writes ``experiments/results/profile_step.json`` (or
``--out``).
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import platform
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import jax
import jax.numpy as jnp

from experiments.bench_env import _ints, time_step
from xuav_jax import cli, tree
from xuav_jax.files import portable_command
from xuav_jax.scenes.layout import WORKSPACE_HALF
from xuav_jax.sim import depth
from xuav_jax.sim.env import EnvConfig, make_env

RESULTS = Path(__file__).resolve().parent / "results"
FULL_STEP = object()  # a part timed by bench_env.time_step


def _time(run, carry, key, min_seconds: float) -> tuple[float, int, float]:
    """Seconds per call (after compile + 2 warm-up calls), calls timed, first-call seconds."""
    t0 = time.perf_counter()
    carry = run(carry, key)
    jax.block_until_ready(carry)
    first = time.perf_counter() - t0
    for i in range(2):
        carry = run(carry, jax.random.fold_in(key, i))
    jax.block_until_ready(carry)
    calls, t0 = 0, time.perf_counter()
    while True:
        carry = run(carry, jax.random.fold_in(key, 100 + calls))
        jax.block_until_ready(carry)
        calls += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= min_seconds or (calls >= 2 and elapsed * (calls + 1) / calls > 4 * min_seconds):
            return elapsed / calls, calls, first


def _pose_scan(fn, n: int, scan: int):
    """A jitted scan of ``scan`` steps of ``fn(xy, yaw) -> pytree`` over ``n`` random poses that move."""

    def body(carry, k):
        xy, yaw, acc = carry
        k1, k2 = jax.random.split(k)
        xy = jnp.clip(xy + jax.random.normal(k1, xy.shape, jnp.float32), -WORKSPACE_HALF, WORKSPACE_HALF)
        yaw = yaw + 0.1 * jax.random.normal(k2, yaw.shape, jnp.float32)
        out = jax.vmap(fn)(xy, yaw)
        leaf = jax.tree_util.tree_leaves(out)[0]
        return (xy, yaw, acc + leaf.reshape(n, -1)[:, 0].astype(jnp.float32)), None

    run = jax.jit(lambda c, k: jax.lax.scan(body, c, jax.random.split(k, scan))[0])
    kx, ky = jax.random.split(jax.random.PRNGKey(1))
    carry = (jax.random.uniform(kx, (n, 2), jnp.float32, -WORKSPACE_HALF, WORKSPACE_HALF),
             jax.random.uniform(ky, (n,), jnp.float32, -jnp.pi, jnp.pi), jnp.zeros((n,), jnp.float32))
    return run, carry


def _step_scan(env, n: int, scan: int):
    """Full env steps with random actions (as bench_env), episode resets included."""
    from xuav_jax.sim.wrappers import auto_reset

    env = auto_reset(env)
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(2), n))

    def body(s, k):
        a = jax.random.uniform(k, (n, env.action_size), jnp.float32, -1.0, 1.0)
        return jax.vmap(env.step)(s, a), None

    return jax.jit(lambda s, k: jax.lax.scan(body, s, jax.random.split(k, scan))[0]), state


def _physics_scan(env, n: int, scan: int):
    """The control step's MJX substeps alone (``dynamics.physics_step``: the velocity controller included)."""
    from xuav_jax.sim import dynamics

    data = jax.vmap(lambda _: env._data0)(jnp.arange(n))

    def body(d, k):
        a = jax.random.uniform(k, (n, 2), jnp.float32, -1.0, 1.0)
        return jax.vmap(lambda d1, a1: dynamics.physics_step(env._mjx_model, d1, a1, env.config.substeps))(d, a), None

    return jax.jit(lambda d, k: jax.lax.scan(body, d, jax.random.split(k, scan))[0]), data


def kernel_summary(trace_dir: str, top: int) -> dict:
    """Device kernels by total time from a ``jax.profiler`` trace (the device planes' events)."""
    from jax.profiler import ProfileData

    paths = glob.glob(f"{trace_dir}/**/*.xplane.pb", recursive=True)
    if not paths:
        return {"error": "no trace file written"}
    data = ProfileData.from_file(paths[0])
    device_planes = [p for p in data.planes if "/device:" in p.name]
    planes = device_planes or [p for p in data.planes if p.name.startswith("/host:CPU")]
    totals, counts = defaultdict(float), defaultdict(int)
    for plane in planes:
        for line in plane.lines:
            if not device_planes and "XLA" not in line.name and "Thunk" not in line.name and "tf_Compute" not in line.name:
                continue
            for ev in line.events:
                totals[ev.name] += ev.duration_ns
                counts[ev.name] += 1
    whole = sum(totals.values()) or 1.0
    ranked = sorted(totals.items(), key=lambda kv: -kv[1])[:top]
    return {"planes": [p.name for p in planes], "total_ms": whole / 1e6,
            "kernels": [{"name": k[:160], "ms": v / 1e6, "share": v / whole, "count": counts[k]} for k, v in ranked]}


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.profile_step", description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="suburban", choices=("suburban", "urban"), help="scene to profile")
    p.add_argument("--camera", default="exact", choices=depth.METHODS, help="depth camera method (depth.CameraConfig.method)")
    p.add_argument("--envs", type=_ints, default=[256], help="comma-separated env counts (default 256)")
    p.add_argument("--scan", type=int, default=10, help="steps per jitted call")
    p.add_argument("--min-seconds", type=float, default=2.0, help="time each part at least this long")
    p.add_argument("--selection", default="first,nearest", help="culling selection modes to time, comma-separated")
    p.add_argument("--col-groups", default="", help="also time the full step with these image-strip counts, comma-separated (each must divide the ray columns)")
    p.add_argument("--trace", action="store_true", help="also trace the full step at the largest env count")
    p.add_argument("--top", type=int, default=25, help="kernels listed from the trace")
    p.add_argument("--out", default=str(RESULTS / "profile_step.json"), help="result JSON path")
    args = p.parse_args(argv)
    modes = [m for m in args.selection.split(",") if m]
    bad = [m for m in modes if m not in ("first", "nearest")]
    if args.scan < 1 or not args.min_seconds >= 0 or bad or not modes:
        p.error("--scan must be >= 1, --min-seconds >= 0 (0: one timed call), --selection a list of first/nearest")
    dev = jax.devices()[0]
    device = f"{dev.platform}: {dev.device_kind} ({platform.processor() or platform.machine()})"
    env = make_env(tree.replace(EnvConfig(scene=args.scene), "camera.method", args.camera))
    cam = env.config.camera
    envs = {m: env if m == cam.selection else make_env(tree.replace(env.config, "camera.selection", m))
            for m in modes}
    try:
        groups = [int(g) for g in args.col_groups.split(",") if g]
    except ValueError:
        p.error(f"--col-groups must be comma-separated integers, got {args.col_groups!r}")
    if any(g < 1 or cam.cols % g for g in groups):
        p.error(f"--col-groups values must divide the {cam.cols} ray columns")
    strip_envs = {}
    for g in groups:
        if g == cam.col_groups:
            continue
        for m in modes:
            e = make_env(tree.replace(env.config, "camera", dataclasses.replace(cam, selection=m, col_groups=g)))
            strip_envs[(g, m)] = e
            print(f"col_groups {g}, {m}: K per type {e.tables.k}", flush=True)
    result = {"command": portable_command("experiments.profile_step", sys.argv[1:] if argv is None else argv),
              "device": device, "jax": jax.__version__, "scene": args.scene, "camera": cam.method, "rays": cam.num_rays,
              "k_per_type": dict(zip(depth.PRIMITIVE_TYPES, env.tables.k)),
              "candidates_per_type": dict(zip(depth.PRIMITIVE_TYPES, (int(env.tables.table(t).cells.shape[1])
                                                                     for t in depth.PRIMITIVE_TYPES))),
              "substeps": env.config.substeps, "scan": args.scan, "col_groups": cam.col_groups, "rows": []}
    result["k_by_col_groups"] = {str(g): list(e.tables.k) for (g, m), e in strip_envs.items() if m == modes[0]}
    print(f"device: {device}")
    key = jax.random.PRNGKey(0)

    def save():
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")

    for n in args.envs:
        parts = {}
        for mode in modes:
            c = dataclasses.replace(cam, selection=mode)
            parts[f"full[{mode}]"] = (FULL_STEP, envs[mode])
            parts[f"depth[{mode}]"] = _pose_scan(
                lambda xy, yaw, c=c: depth.grid_features(env.tables, xy, yaw, c)[0],
                n, args.scan)
            parts[f"cull[{mode}]"] = _pose_scan(lambda xy, yaw, c=c: depth.cull(env.tables, xy, yaw, c)[0], n, args.scan)
        for (g, m), e in strip_envs.items():
            parts[f"full[{m}, {g} strips]"] = (FULL_STEP, e)
        parts["physics"] = _physics_scan(env, n, args.scan)
        parts["nearest_obstacle"] = _pose_scan(
            lambda xy, yaw: depth.nearest_obstacle(env.tables, jnp.concatenate([xy, jnp.full((1,), 20.0, jnp.float32)])),
            n, args.scan)
        row = {"num_envs": n}
        for name, item in parts.items():
            if item[0] is FULL_STEP:
                r = time_step(item[1], n, args.scan, args.min_seconds)
                rate, calls, first = r["env_steps_per_s"], r["timed_env_steps"] // (n * args.scan), r["first_call_s"]
            else:
                sec, calls, first = _time(item[0], item[1], key, args.min_seconds)
                rate = n * args.scan / sec
            row[name] = {"env_steps_per_s": rate, "ns_per_env_step": 1e9 / rate, "calls": calls, "first_call_s": first}
            print(f"{n:6d} envs  {name:26s} {rate:14,.0f} env-steps/s  {1e9 / rate:8.1f} ns/env-step", flush=True)
        result["rows"].append(row)
        save()  # each env count as it finishes
    if args.trace:
        n = max(args.envs)
        run, state = _step_scan(env, n, args.scan)
        state = run(state, key)
        state = run(state, key)
        jax.block_until_ready(state)
        with tempfile.TemporaryDirectory() as tmp:
            with jax.profiler.trace(tmp):
                for i in range(3):
                    state = run(state, jax.random.fold_in(key, i))
                jax.block_until_ready(state)
            try:
                summary = kernel_summary(tmp, args.top)
            except Exception as e:  # a profiler without device planes or a changed API: keep the timings
                summary = {"error": f"{type(e).__name__}: {e}"}
        summary.update(num_envs=n, calls=3, selection=cam.selection)
        result["trace"] = summary
        for k in summary.get("kernels", []):
            print(f"  {k['share']:6.1%} {k['ms']:9.2f} ms x{k['count']:<5d} {k['name'][:100]}")
    save()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
