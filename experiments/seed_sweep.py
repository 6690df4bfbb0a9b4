"""Train one recipe on several seeds at once and collect each run's chosen policy.

``python -m experiments.seed_sweep --seeds 1,2,3,4 -- --preset cpu --time-budget-s 240``
starts one ``python -m xuav_jax.train --seed S --name seed-S`` process per seed, all at the
same time (on a GPU the small per-step kernels of the cpu preset leave it mostly idle, so
several runs share it well; on a 2-core CPU run one seed at a time), with the flags after
``--`` passed to every run.  ``--concurrency`` caps how many run at once.  When all are done
it copies each run's ``policy.msgpack``/``policy.json``/``result.json``/``evals.json`` to
``--collect DIR/seed-S/`` (a few files: the device tool returns few) and writes a summary:
per seed, the env steps, the selection score of the chosen policy (the validation layouts
of ``--select-scene-seeds``), its final success on fresh training-env episodes, the wall
clock and the exit status.  Pick among the runs with ``experiments.select_policy``; never
by the evaluation table's rows.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from xuav_jax import cli
from xuav_jax.files import portable_command

RESULTS = Path(__file__).resolve().parent / "results"
KEEP = ("policy.msgpack", "policy.json", "result.json", "evals.json", "progress.csv")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    original = list(argv)
    extra = []
    if "--" in argv:
        cut = argv.index("--")
        argv, extra = argv[:cut], argv[cut + 1:]
    p = cli.OneLineParser(prog="python -m experiments.seed_sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=cli.seed_list, default=[1, 2, 3, 4], help="training seeds, e.g. 1-4 (default) or 1,3")
    p.add_argument("--concurrency", type=int, default=0, help="runs at once (0 = all)")
    p.add_argument("--runs-dir", default="runs/sweep", help="where the runs' folders go")
    p.add_argument("--collect", default=None, help="copy each run's policy and result here (default: none)")
    p.add_argument("--mem-fraction", type=float, default=0.0,
                   help="XLA_PYTHON_CLIENT_MEM_FRACTION per run on a GPU (0 = 0.9 / runs at once)")
    p.add_argument("--out", default=str(RESULTS / "seed_sweep.json"), help="summary JSON path")
    args = p.parse_args(argv)
    seeds = args.seeds
    if any(a in ("--seed", "--name", "--runs-dir", "--resume") for a in extra):
        p.error("--seed, --name, --runs-dir and --resume are set per run by the sweep")
    if args.concurrency < 0 or not 0.0 <= args.mem_fraction < 1.0:
        p.error("--concurrency must be >= 0 and --mem-fraction in [0, 1)")
    width = args.concurrency or len(seeds)
    env = dict(os.environ, XLA_PYTHON_CLIENT_MEM_FRACTION=str(args.mem_fraction or round(0.9 / width, 3)),
               XLA_PYTHON_CLIENT_PREALLOCATE="false")
    runs_dir = Path(args.runs_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    pending, running, done = list(seeds), {}, {}
    t0 = time.perf_counter()
    while pending or running:
        while pending and len(running) < width:
            s = pending.pop(0)
            cmd = [sys.executable, "-m", "xuav_jax.train", "--seed", str(s), "--name", f"seed-{s}",
                   "--runs-dir", str(runs_dir), *extra]
            log = (runs_dir / f"seed-{s}.log").open("w")
            running[s] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), time.perf_counter(), cmd)
            print(f"started seed {s}: {' '.join(cmd)}", flush=True)
        time.sleep(2.0)
        for s, (proc, start, cmd) in list(running.items()):
            if proc.poll() is not None:
                done[s] = {"returncode": proc.returncode, "process_wall_clock_s": round(time.perf_counter() - start, 1),
                           "command": " ".join(["python", "-m", "xuav_jax.train", *cmd[3:]])}
                del running[s]
                print(f"seed {s} finished (exit {proc.returncode}) after {done[s]['process_wall_clock_s']:.0f} s", flush=True)
    rows = []
    for s in seeds:
        run = runs_dir / f"seed-{s}"
        row = {"seed": s, **done[s]}
        if (run / "result.json").is_file():
            r = json.loads((run / "result.json").read_text())
            card = json.loads((run / "policy.json").read_text()) if (run / "policy.json").is_file() else {}
            row.update(env_steps=r["env_steps"], training_wall_clock_s=r["wall_clock_s"],
                       policy_env_steps=r["policy_env_steps"], final_success_rate=r["final_success_rate"],
                       selection_env=card.get("selection_env"), selection_success_rate=card.get("selection_success_rate"),
                       device=r["device"])
        if args.collect:
            dest = Path(args.collect) / f"seed-{s}"
            dest.mkdir(parents=True, exist_ok=True)
            for name in KEEP:
                if (run / name).is_file():
                    shutil.copy2(run / name, dest / name)
        rows.append(row)
        print(json.dumps(row), flush=True)
    summary = {"command": portable_command("experiments.seed_sweep", original),
               "wall_clock_s": round(time.perf_counter() - t0, 1), "runs": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(summary, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0 if all(r["returncode"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
