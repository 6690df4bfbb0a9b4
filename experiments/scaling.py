"""Multi-GPU scaling: env throughput, SAC training rate and time to 95% success on 1, 2, 4, 8 devices.

``python -m experiments.scaling [--devices 1,2,4,8] [--envs-per-device 16384] [--train-budget-s 300]
[--no-train] [--out experiments/results/scaling.json]`` measures, for each device count N (counts
above ``jax.device_count()`` are skipped, and said so), in subprocesses so that each gets a
fresh JAX:

* **env throughput**: ``python -m experiments.bench_env --devices N --envs N*E --no-bruteforce``
  (the full step with the culled depth grid, E = ``--envs-per-device``).  If it runs out of
  device memory, E is halved (down to ``--min-envs-per-device``) and kept for the larger N, so
  every N is measured at the same per-device load: the largest power-of-two share of the
  requested E that fits.
* **training** (unless ``--no-train``): ``python -m xuav_jax.train --preset gpu --devices N``
  with the preset scaled to N: ``N x`` its envs, batch and replay (each device holds what one
  GPU holds), a step cap high enough that ``--train-budget-s`` alone ends the run, and a
  deterministic evaluation every ``--eval-every-steps``.  From its ``result.json``: env-steps/s
  and SAC updates/s over the whole run (``env_steps`` and ``updates`` over ``wall_clock_s``,
  first compilation and evaluations included), the same in steady state (median over the
  logged calls of ``progress.csv`` once updates run, evaluations excluded), and the first
  ``wall_clock_s`` of ``eval_curve`` with success >= 95% (null if never).

Scaling efficiency (the headline) is ``thr(N) / (N x thr(1))`` of the env throughput (weak
scaling: equal envs per device); without N = 1 the smallest measured N is the base.  Writes
``--out`` after every finished N (so a killed run keeps the finished ones) with the device
names, every exact command and the per-N numbers, and a two-panel plot beside it (same name,
``.png``): throughput with the ideal line, and time to 95%, against N.  ``--merge`` keeps
the other device counts of an existing ``--out`` made with the same settings, so the counts
can be measured in separate calls (e.g. one per 10-minute device command).

Small runs (a CPU check): ``--preset cpu``, ``--train-envs-per-device``, ``--batch-per-device``,
``--replay-per-device`` and ``--train-args "..."`` (extra ``xuav_jax.train`` flags, appended
last so they override) / ``--bench-args "..."`` (extra ``bench_env`` flags).  On a CPU,
``XLA_FLAGS=--xla_force_host_platform_device_count=2`` makes 2 devices.
"""

from __future__ import annotations

import argparse
import collections
import csv
import json
import math
import os
import shlex
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from xuav_jax import cli

RESULTS = Path(__file__).resolve().parent / "results"
SUCCESS_TARGET = 0.95
NO_STEP_CAP = 10**12  # --total-env-steps: the time budget alone stops a run
OOM_MARKERS = ("RESOURCE_EXHAUSTED", "out of memory", "Out of memory", "OOM")
# settings that must agree for --merge to combine rows of two invocations
MERGE_KEYS = ("envs_per_device_requested", "train", "preset", "train_budget_s", "eval_every_steps", "train_envs_per_device",
              "batch_per_device", "replay_per_device", "train_args", "bench_args", "platform", "device_kind")


def _counts(text: str) -> list[int]:
    """``"1,2,4,8"`` -> sorted distinct positive ints (``ArgumentTypeError`` otherwise)."""
    try:
        vals = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not vals or min(vals) < 1:
        raise argparse.ArgumentTypeError(f"device counts must be integers >= 1, got {text!r}")
    return sorted(set(vals))


def _split_args(text: str) -> list[str]:
    try:
        return shlex.split(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"cannot split {text!r}: {e}") from None


def build_parser() -> argparse.ArgumentParser:
    p = cli.OneLineParser(prog="python -m experiments.scaling", description=__doc__.split("\n\n")[0])
    p.add_argument("--devices", type=_counts, default="1,2,4,8", metavar="N,N,...",
                   help="comma-separated device counts; counts above jax.device_count() are skipped (default 1,2,4,8)")
    p.add_argument("--envs-per-device", type=cli.integer(1, what="--envs-per-device"), default=16384, metavar="E",
                   help="env count per device of the throughput benchmark (halved on out-of-memory; default 16384)")
    p.add_argument("--min-envs-per-device", type=cli.integer(1, what="--min-envs-per-device"), default=None, metavar="E",
                   help="stop halving --envs-per-device below this (default: 1024, or E if smaller)")
    p.add_argument("--train-budget-s", type=cli.number(0, "--train-budget-s", inclusive=False), default=300.0, metavar="S",
                   help="wall-clock budget of each training run (default 300)")
    p.add_argument("--eval-every-steps", type=cli.integer(1, what="--eval-every-steps"), default=500_000, metavar="N",
                   help="env steps between deterministic evaluations during training (default 500000)")
    p.add_argument("--no-train", action="store_true", help="throughput only: skip the training runs")
    p.add_argument("--preset", default="gpu", help="training preset scaled to the device count: gpu (default) or cpu")
    p.add_argument("--train-envs-per-device", type=cli.integer(1, what="--train-envs-per-device"), default=None, metavar="E",
                   help="training envs per device (default: the preset's num_envs, 1024 for gpu)")
    p.add_argument("--batch-per-device", type=cli.integer(1, what="--batch-per-device"), default=None, metavar="B",
                   help="SAC batch per device (default: the preset's batch_size, 4096 for gpu)")
    p.add_argument("--replay-per-device", type=cli.integer(1, what="--replay-per-device"), default=None, metavar="R",
                   help="replay rows per device, rounded up to a multiple of the training envs per device "
                        "(default: the preset's replay_capacity, 2097152 for gpu)")
    p.add_argument("--train-args", type=_split_args, default="", metavar="'FLAGS'",
                   help="extra xuav_jax.train flags, appended last (e.g. '--eval-episodes 4'; one flag alone: --train-args=--flag)")
    p.add_argument("--bench-args", type=_split_args, default="", metavar="'FLAGS'",
                   help="extra experiments.bench_env flags (e.g. '--min-seconds 1')")
    p.add_argument("--runs-dir", default="runs/scaling",
                   help="training run folders go to <runs-dir>/<date-time>/scale_<N>/ (default runs/scaling)")
    p.add_argument("--merge", action="store_true",
                   help="keep the other device counts of an existing --out made with the same settings")
    p.add_argument("--out", default=str(RESULTS / "scaling.json"),
                   help="result JSON, the plot beside it as .png (default experiments/results/scaling.json)")
    p.add_argument("--note", default=None, help="text stored under the JSON's 'note' key")
    return p


# ---------------------------------------------------------------- arithmetic (no JAX, no subprocess)

def efficiency(throughput: dict[int, float]) -> tuple[int | None, dict[int, float]]:
    """Weak-scaling efficiency ``thr(N) / ((N / base) x thr(base))`` per N; base = smallest N.

    With N = 1 measured this is ``thr(N) / (N x thr(1))``.  Returns ``(base, {N: eff})``;
    counts with no throughput (None, NaN, <= 0) are left out.
    """
    ok = {n: t for n, t in throughput.items() if t is not None and math.isfinite(t) and t > 0}
    if not ok:
        return None, {}
    base = min(ok)
    return base, {n: t / ((n / base) * ok[base]) for n, t in sorted(ok.items())}


def first_reaching(eval_curve: dict, target: float = SUCCESS_TARGET) -> tuple[float | None, int | None]:
    """``(wall_clock_s, env_steps)`` of the first evaluation with success >= ``target``, else ``(None, None)``."""
    for t, s, r in zip(eval_curve.get("wall_clock_s", []), eval_curve.get("env_steps", []),
                       eval_curve.get("success_rate", [])):
        if r is not None and r >= target:
            return float(t), int(s)
    return None, None


def steady_rates(progress_rows: list[dict], steps_per_call: int, batch_size: int) -> dict:
    """Median env-steps/s and updates/s over logged calls after the first that ran updates.

    ``progress.csv`` rows hold ``steps_per_s`` of each call (evaluations excluded) and the
    cumulative ``updates``; a call's updates/s is its update count times its calls/s.  The
    first call with updates is dropped (it may hold the first compilation of the update).
    """
    env_rates, upd_rates, prev = [], [], None
    for row in progress_rows:
        updates, sps = int(float(row["updates"])), float(row["steps_per_s"])
        if prev is not None and updates > prev > 0 and sps > 0:  # a call after the first with updates
            env_rates.append(sps)
            upd_rates.append((updates - prev) * sps / steps_per_call)
        prev = updates
    if not env_rates:
        return {"steady_calls": 0, "steady_env_steps_per_s": None, "steady_updates_per_s": None,
                "steady_samples_per_s": None}
    upd = statistics.median(upd_rates)
    return {"steady_calls": len(env_rates), "steady_env_steps_per_s": round(statistics.median(env_rates), 1),
            "steady_updates_per_s": round(upd, 2), "steady_samples_per_s": round(upd * batch_size, 1)}


def train_flags(n: int, budget_s: float, eval_every_steps: int, envs_per_device: int, batch_per_device: int,
                replay_per_device: int) -> tuple[list[str], dict]:
    """Flags scaling ``preset`` to ``n`` devices, and the global sizes they set."""
    num_envs, batch = envs_per_device * n, batch_per_device * n
    per_dev = -(-replay_per_device // envs_per_device) * envs_per_device  # multiple of the per-device envs
    sizes = {"num_envs": num_envs, "batch_size": batch, "replay_capacity": per_dev * n}
    flags = ["--num-envs", str(num_envs), "--batch-size", str(batch), "--replay-capacity", str(per_dev * n),
             "--total-env-steps", str(NO_STEP_CAP), "--time-budget-s", f"{budget_s:g}", "--eval-every-steps", str(eval_every_steps)]
    return flags, sizes


# ---------------------------------------------------------------- subprocesses

def _display(cmd: list[str]) -> str:
    """The command as a user types it: ``python -m ...``, with XLA_FLAGS in front when set."""
    text = shlex.join(["python", *cmd[1:]]) if cmd[0] == sys.executable else shlex.join(cmd)
    flags = os.environ.get("XLA_FLAGS")
    return f"XLA_FLAGS={shlex.quote(flags)} {text}" if flags else text


def _run(cmd: list[str], tag: str) -> tuple[int, list[str]]:
    """Run ``cmd``, echoing its output prefixed with ``tag``; exit status and its last 40 lines."""
    tail: collections.deque[str] = collections.deque(maxlen=40)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
    try:
        for line in proc.stdout:
            line = line.rstrip("\n")
            tail.append(line)
            print(f"[{tag}] {line}", flush=True)
        return proc.wait(), list(tail)
    except BaseException:
        proc.kill()
        proc.wait()
        raise


def _device_info() -> dict:
    """Device count and names, asked of a fresh process (the parent never starts a backend:
    on a GPU it would hold every card's memory while the measurements run)."""
    code = ("import json, jax; d = jax.devices(); print(json.dumps({'device_count': jax.device_count(), "
            "'platform': d[0].platform, 'device_kind': d[0].device_kind, 'devices': [x.device_kind for x in d], "
            "'jax': jax.__version__}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"could not list the devices: {(out.stderr.strip().splitlines() or ['?'])[-1]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench(n: int, envs_per_device: int, min_envs: int, extra: list[str], tmp: Path) -> tuple[dict, int]:
    """bench_env on ``n`` devices; halves the per-device envs on out-of-memory.  (row, envs per device used)."""
    attempts = []
    e = envs_per_device
    while True:
        out = tmp / f"bench_{n}_{e}.json"
        cmd = [sys.executable, "-m", "experiments.bench_env", "--devices", str(n), "--envs", str(n * e),
               "--no-bruteforce", *extra, "--out", str(out)]
        t0 = time.perf_counter()
        rc, tail = _run(cmd, f"bench N={n}")
        attempt = {"command": _display(cmd), "envs_per_device": e, "exit_status": rc,
                   "process_s": round(time.perf_counter() - t0, 1)}
        if rc == 0:
            r = json.loads(out.read_text())
            best = r["best_culled"]
            row = next(c for c in r["culled"] if c["num_envs"] == best["num_envs"])
            res = {"command": attempt["command"], "num_envs": n * e, "envs_per_device": e,
                   "env_steps_per_s": best["env_steps_per_s"],
                   "env_steps_per_s_per_device": best["env_steps_per_s"] / n,
                   "first_call_s": row["first_call_s"], "timed_env_steps": row["timed_env_steps"],
                   "culling_overflows": row["culling_overflows"], "device": r["device"], "settings": r["settings"],
                   "process_s": attempt["process_s"]}
            if attempts:
                res["failed_attempts"] = attempts
            return res, e
        oom = any(m in line for line in tail for m in OOM_MARKERS)
        attempt["error"] = tail[-1] if tail else ""
        attempts.append(attempt)
        if oom and e // 2 >= min_envs:
            print(f"[bench N={n}] out of memory at {e} envs per device; trying {e // 2}", flush=True)
            e //= 2
            continue
        return {"error": "out of memory" if oom else f"exit status {rc}", "failed_attempts": attempts}, envs_per_device


def train(n: int, flags: list[str], sizes: dict, preset_name: str, extra: list[str], runs_dir: Path, tmp: Path) -> dict:
    """One training run on ``n`` devices; its rates and time to 95% from result.json and progress.csv."""
    name = f"scale_{n}"
    result_json = tmp / f"train_{n}.json"
    cmd = [sys.executable, "-m", "xuav_jax.train", "--scene", "suburban", "--preset", preset_name, "--devices", str(n),
           *flags, "--runs-dir", str(runs_dir), "--name", name, "--result-json", str(result_json), *extra]
    t0 = time.perf_counter()
    rc, tail = _run(cmd, f"train N={n}")
    process_s = round(time.perf_counter() - t0, 1)
    if rc != 0 or not result_json.is_file():
        return {"command": _display(cmd), "error": f"exit status {rc}: {tail[-1] if tail else ''}", "process_s": process_s}
    r = json.loads(result_json.read_text())
    wall = float(r["wall_clock_s"])
    t95, s95 = first_reaching(r["eval_curve"])
    config = r["config"]
    progress_csv = runs_dir / name / "progress.csv"
    with progress_csv.open(newline="") as f:
        rows = list(csv.DictReader(f))
    steps_per_call = config["num_envs"] * config["iterations_per_call"]
    out = {"command": _display(cmd), "run_dir": r["run_dir"], "device": r["device"], "devices": r["devices"],
           **{k: config[k] for k in ("num_envs", "replay_capacity", "updates_per_iteration", "iterations_per_call",
                                     "learning_starts")},
           "batch_size": config["sac"]["batch_size"],
           "env_steps": r["env_steps"], "updates": r["updates"], "wall_clock_s": wall,
           "process_wall_clock_s": r.get("process_wall_clock_s"), "process_s": process_s,
           "env_steps_per_s": round(r["env_steps"] / wall, 1) if wall > 0 else None,
           "updates_per_s": round(r["updates"] / wall, 2) if wall > 0 else None,
           **steady_rates(rows, steps_per_call, config["sac"]["batch_size"]),
           "time_to_95_s": t95, "env_steps_to_95": s95,
           "best_eval_success": max(r["eval_curve"]["success_rate"], default=None),
           "final_success_rate": r["final_success_rate"], "eval_curve": r["eval_curve"]}
    if sizes and (sizes["num_envs"], sizes["batch_size"]) != (out["num_envs"], out["batch_size"]):
        out["warning"] = f"--train-args changed the scaled sizes {sizes} (the run used those in this row)"
    return out


def merge_previous(result: dict, old: dict, todo: list[int]) -> None:
    """Keep ``old``'s rows for device counts not in ``todo`` (``ValueError`` if its settings differ)."""
    differ = [k for k in MERGE_KEYS if old.get(k) != result[k]]
    if differ:
        raise ValueError(f"made with other settings ({', '.join(differ)}); choose another --out")
    result["invocations"] = old.get("invocations", []) + result["invocations"]
    result["per_devices"] = [r for r in old.get("per_devices", []) if r["devices"] not in todo] + result["per_devices"]
    result["device_count"] = max(old.get("device_count", 0), result["device_count"])
    if "note" in old and "note" not in result:
        result["note"] = old["note"]


# ---------------------------------------------------------------- output

def summarise(result: dict) -> None:
    """(Re)compute the efficiency and the summary table from ``result["per_devices"]``."""
    rows = sorted(result["per_devices"], key=lambda r: r["devices"])
    result["per_devices"] = rows
    thr = {r["devices"]: r["env"].get("env_steps_per_s") for r in rows}
    base, eff = efficiency(thr)
    tthr = {r["devices"]: (r.get("train") or {}).get("steady_env_steps_per_s") for r in rows}
    _, teff = efficiency(tthr)
    for r in rows:
        n = r["devices"]
        r["env_scaling_efficiency"] = eff.get(n)
        if r.get("train") is not None:
            r["train_scaling_efficiency_steady"] = teff.get(n)
    result["efficiency_base_devices"] = base
    result["headline"] = {
        "what": "env-throughput scaling efficiency thr(N) / (N x thr(1)) at equal envs per device"
                + ("" if base in (None, 1) else f" (no 1-device row: relative to {base} devices)"),
        "target_at_8": 0.8,
        "efficiency": {str(n): round(e, 4) for n, e in eff.items()},
        "meets_target_at_8": None if 8 not in eff else eff[8] >= 0.8,
    }
    result["table"] = [{"devices": r["devices"], "num_envs": r["env"].get("num_envs"),
                        "env_steps_per_s": r["env"].get("env_steps_per_s"),
                        "env_scaling_efficiency": r["env_scaling_efficiency"],
                        **({} if r.get("train") is None else {
                            f"train_{k}": r["train"].get(k) for k in ("env_steps_per_s", "updates_per_s", "steady_env_steps_per_s",
                                                                      "steady_updates_per_s", "time_to_95_s", "best_eval_success")})}
                       for r in rows]


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["per_devices"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    env_pts = [(r["devices"], r["env"]["env_steps_per_s"]) for r in rows if r["env"].get("env_steps_per_s")]
    ns = [r["devices"] for r in rows] or [1]
    if env_pts:
        base = result["efficiency_base_devices"]
        tb = dict(env_pts)[base]
        ax1.plot(ns, [tb * n / base for n in ns], "--", color="grey", label="ideal: N x thr(1)" if base == 1 else f"ideal: N/{base} x thr({base})")
        ax1.plot(*zip(*env_pts), "o-", label="env step with depth grid (bench_env)")
        for n, t in env_pts:
            e = next(r["env_scaling_efficiency"] for r in rows if r["devices"] == n)
            ax1.annotate(f"{100 * e:.0f}%", (n, t), textcoords="offset points", xytext=(4, -12), fontsize=8)
    tr_pts = [(r["devices"], r["train"]["steady_env_steps_per_s"]) for r in rows
              if (r.get("train") or {}).get("steady_env_steps_per_s")]
    if tr_pts:
        ax1.plot(*zip(*tr_pts), "s-", label="training, steady (env steps/s)")
    ax1.set_xscale("log", base=2)
    ax1.set_yscale("log")
    ax1.set_xticks(ns, [str(n) for n in ns])
    ax1.set_xlabel("devices")
    ax1.set_ylabel("env steps/s")
    ax1.set_title("throughput (labels: scaling efficiency)")
    ax1.grid(alpha=0.3, which="both")
    ax1.legend(fontsize=8)
    trained = [r for r in rows if r.get("train") is not None and "error" not in r["train"]]
    reached = [(r["devices"], r["train"]["time_to_95_s"]) for r in trained if r["train"]["time_to_95_s"] is not None]
    if reached:
        ax2.plot(*zip(*reached), "o-")
    for r in trained:
        if r["train"]["time_to_95_s"] is None:
            ax2.annotate(f"not reached in {r['train']['wall_clock_s']:.0f} s\n(best {r['train']['best_eval_success']:.0%})",
                         (r["devices"], 0.5), xycoords=("data", "axes fraction"), ha="center", fontsize=8, rotation=90)
    ax2.set_xscale("log", base=2)
    ax2.set_xticks(ns, [str(n) for n in ns])
    ax2.set_xlim(min(ns) / 1.5, max(ns) * 1.5)
    if not reached:
        ax2.set_ylim(0, 1)
        ax2.set_yticks([])
    ax2.set_xlabel("devices")
    ax2.set_ylabel("wall clock to 95% success (s)")
    ax2.set_title("time to 95% suburban success" if trained else "time to 95%: not trained (--no-train)")
    ax2.grid(alpha=0.3)
    title = f"{result['platform']}: {result['device_kind']} ({result['device_count']} present)"
    if result.get("note"):  # e.g. "Script check only, NOT a scaling measurement"
        title += "\n" + result["note"].split(":")[0].split(". ")[0][:100]
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write(result: dict, out: Path) -> None:
    summarise(result)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(out)  # atomic: a kill never leaves half a file
    plot(result, out.with_suffix(".png"))


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = build_parser()
    args = p.parse_args(argv)
    from xuav_jax.config import ConfigError
    from xuav_jax.config import preset as get_preset

    try:
        preset = get_preset(args.preset)
    except ConfigError as e:
        p.error(str(e))
    if args.min_envs_per_device is None:
        args.min_envs_per_device = min(1024, args.envs_per_device)
    if args.min_envs_per_device > args.envs_per_device:
        p.error("--min-envs-per-device must be <= --envs-per-device")
    out = Path(args.out)
    if not out.resolve().parent.is_dir():
        p.error(f"--out {args.out}: its folder does not exist")
    envs_dev = args.train_envs_per_device or preset.train.num_envs
    batch_dev = args.batch_per_device or preset.sac.batch_size
    replay_dev = args.replay_per_device or preset.train.replay_capacity

    try:
        info = _device_info()
    except RuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"devices: {info['device_count']} x {info['platform']}: {info['device_kind']} (jax {info['jax']})", flush=True)
    todo = [n for n in args.devices if n <= info["device_count"]]
    skipped = [{"devices": n, "reason": f"only {info['device_count']} {info['platform']} device(s) present"}
               for n in args.devices if n > info["device_count"]]
    for s in skipped:
        print(f"skipping {s['devices']} devices: {s['reason']}", file=sys.stderr, flush=True)
    if not todo:
        p.error(f"no requested device count fits the {info['device_count']} device(s) present")

    settings = {"envs_per_device_requested": args.envs_per_device, "train": not args.no_train, "preset": args.preset,
                "train_budget_s": args.train_budget_s, "eval_every_steps": args.eval_every_steps,
                "train_envs_per_device": envs_dev, "batch_per_device": batch_dev, "replay_per_device": replay_dev,
                "train_args": args.train_args, "bench_args": args.bench_args,
                "platform": info["platform"], "device_kind": info["device_kind"]}
    invocation = {"command": shlex.join(["python", "-m", "experiments.scaling", *argv]),
                  "xla_flags": os.environ.get("XLA_FLAGS"), "python": sys.executable,
                  "started": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "devices_measured": todo, "skipped": skipped}
    result = {"what": __doc__.split("\n\n")[0], **settings, "device_count": info["device_count"],
              "devices": info["devices"], "jax": info["jax"], "invocations": [], "per_devices": []}
    if args.note:
        result["note"] = args.note
    if args.merge and out.is_file():
        try:
            merge_previous(result, json.loads(out.read_text()), todo)
        except ValueError as e:
            p.error(f"--merge: {out}: {e}")
    result["invocations"].append(invocation)
    result["notes"] = [
        "env throughput: bench_env's culled full step (physics, depth grid, reward), random actions; "
        "equal envs per device on every N (weak scaling)",
        "training: the preset scaled to N (N x envs, batch and replay; every device holds what one does); "
        "env_steps_per_s and updates_per_s are over the run's wall_clock_s (first compilation and evaluations included); "
        "steady_* are medians over logged calls once updates run (evaluations excluded)",
        f"time_to_95_s: wall_clock_s of the first evaluation (every {args.eval_every_steps} env steps, deterministic policy, "
        "on one device) with success >= 95%; one seed, so a noisy number",
    ]
    runs_dir = Path(args.runs_dir) / time.strftime("%Y%m%d-%H%M%S")
    # a per-device count that ran out of memory before stays halved (equal load on every N)
    e = min([args.envs_per_device] + [r["env"]["envs_per_device"] for r in result["per_devices"]
                                      if "envs_per_device" in r["env"]])
    with tempfile.TemporaryDirectory(prefix="scaling_") as tmp:
        tmp = Path(tmp)
        for n in todo:
            print(f"=== {n} device(s) ===", flush=True)
            env_row, e = bench(n, e, args.min_envs_per_device, args.bench_args, tmp)
            row = {"devices": n, "env": env_row}
            if "error" not in env_row:
                print(f"[N={n}] {env_row['env_steps_per_s']:,.0f} env-steps/s at {env_row['num_envs']} envs", flush=True)
            if not args.no_train:
                flags, sizes = train_flags(n, args.train_budget_s, args.eval_every_steps, envs_dev, batch_dev, replay_dev)
                row["train"] = train(n, flags, sizes, args.preset, args.train_args, runs_dir, tmp)
                t = row["train"]
                if "error" not in t:
                    print(f"[N={n}] training: {t['env_steps_per_s']} env-steps/s, {t['updates_per_s']} updates/s overall; "
                          f"steady {t['steady_env_steps_per_s']} env-steps/s, {t['steady_updates_per_s']} updates/s; "
                          f"time to 95%: {t['time_to_95_s']}", flush=True)
            result["per_devices"].append(row)
            write(result, out)  # after every N: a kill keeps the finished ones
            print(f"[N={n}] wrote {out}", flush=True)
    for r in result["table"]:
        print(json.dumps(r))
    print(f"wrote {out} and {out.with_suffix('.png')}")
    failed = [r["devices"] for r in result["per_devices"] if r["devices"] in todo
              and ("error" in r["env"] or "error" in (r.get("train") or {}))]
    if failed:
        print(f"error: the measurement failed on {failed} device(s); see the JSON's error entries", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    # SIGTERM unwinds like Ctrl-C, so the running measurement is killed with this process
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    sys.exit(main())
