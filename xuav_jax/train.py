"""``make train``: train the SAC navigation policy and write everything under ``runs/<name>/``.

    python -m xuav_jax.train                          # suburban scene, preset from the backend
    python -m xuav_jax.train --scene urban --train.num_envs 8   # any config field: --PATH V, --NAME V or --set PATH=V
    python -m xuav_jax.train --env toy --num-envs 8   # the seconds-long toy env (xuav_jax.sac.toy)
    python -m xuav_jax.train --name NAME --resume     # continue a stopped run
    python -m xuav_jax.train --help                   # every field, with its cpu/gpu preset value
    python -m xuav_jax.train --devices 2              # data-parallel over 2 devices (default: all)

Several hosts: start one process per host with ``--coordinator-address HOST:PORT
--num-processes P --process-id I`` (or ``JAX_COORDINATOR_ADDRESS``, ``JAX_NUM_PROCESSES``,
``JAX_PROCESS_ID``); training then spans every host's devices and only process 0 writes files.
What the run folder holds: :mod:`xuav_jax.sac.run_folder`; the checks made before any work
(the recipe, the folder, its lock: one process per run folder): :class:`xuav_jax.sac.run.Run`.

Exit status: 0 done, 2 bad input (one line on stderr), 1 a non-finite loss or parameter
stopped the run (the last good checkpoint is kept), 130 / 143 / 129 / 131 stopped by SIGINT /
SIGTERM / SIGHUP / SIGQUIT: once
the first training call has ended after the current call, with a checkpoint (``--resume``
continues); before that at once, removing the run folder it made (:mod:`xuav_jax.signals`).
A failure before the first call has ended leaves no run folder either.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from xuav_jax import cli, tree
from xuav_jax import config as cfg
from xuav_jax.errors import UsageError
from xuav_jax.files import atomic_write_bytes, writable_file
from xuav_jax.sac.run import Run, check_name

PROCESS_START = time.perf_counter()
RATE = {"cpu": 3500.0}
"""env-steps/s of a preset's training on its machine, evaluations included, for the estimate
printed up front (2-core CPU: 720k env steps in 623 s, results/train_cpu_720k.json)"""


def build_parser() -> argparse.ArgumentParser:
    """Run options, then one flag per leaf of the config tree (by path, and by name where unique)."""
    # allow_abbrev=False: with one flag per config leaf, a prefix (a renamed flag among them:
    # --eval-every-s of --eval-every-steps) would silently set another field; it is refused instead
    p = cli.OneLineParser(prog="python -m xuav_jax.train", usage="python -m xuav_jax.train [options] (--help lists every config field)",
                          description="Train SAC on the UAV navigation env (or the toy env). Config flags default to the preset's values.",
                          allow_abbrev=False)
    run = p.add_argument_group("run")
    run.add_argument("--env", choices=("toy",), default=None, metavar="toy",
                     help="train on the toy env instead of a scene (the scene is --scene / --env.scene)")
    run.add_argument("--preset", default=None, help=f"config preset: {', '.join(cfg.PRESETS)} (default: from jax.default_backend())")
    run.add_argument("--name", default=None, help="run name; files go to <runs-dir>/<name>/ (default: <scene or toy>-<date>-<time>)")
    run.add_argument("--runs-dir", default="runs", help="folder holding the run folders (default: runs)")
    run.add_argument("--resume", action="store_true", help="continue run --name from its checkpoint (its config, plus any flags given)")
    run.add_argument("--result-json", default=None, help="also copy result.json to this path")
    run.add_argument("--devices", type=cli.positive, default=None, metavar="N",
                     help="split envs, replay and batches over N devices (default: all devices of all processes)")
    dist = p.add_argument_group("several hosts (each process calls jax.distributed.initialize)")
    dist.add_argument("--coordinator-address", default=None, metavar="HOST:PORT",
                      help="process 0's address and a free port (default: $JAX_COORDINATOR_ADDRESS)")
    dist.add_argument("--num-processes", type=cli.positive, default=None, metavar="P", help="processes in the run (default: $JAX_NUM_PROCESSES)")
    dist.add_argument("--process-id", type=cli.non_negative, default=None, metavar="I", help="this process, 0..P-1 (default: $JAX_PROCESS_ID)")
    cli.add_config_arguments(p, cfg.Config(), prefixes=(), presets=cfg.PRESETS)
    return p


def resolve(args, lead: bool = True) -> tuple[cfg.Config, str, Run]:
    """The run's config, env name and :class:`~xuav_jax.sac.run.Run` from parsed args (raises a ``UserError``)."""
    given = {a.partition("=")[0].strip() for a in args.overrides}
    if args.resume:
        if args.name is None:
            raise UsageError("--resume needs --name of the run to continue")
        if args.preset is not None:
            raise UsageError("--preset cannot be combined with --resume (the run keeps its config; override single fields instead)")
        run = Run(args.runs_dir, args.name, lead)
        meta = run.stored()
        try:
            base = cfg.from_dict(meta["config"])
        except (KeyError, TypeError, tree.ConfigError) as e:
            raise UsageError(f"checkpoint {run.checkpoint} has an unreadable config ({e}); "
                                 "it was written by another version") from None
        env_name = args.env or meta.get("env", base.env.scene)
        config = cli.configured(args, base)
    else:
        if args.name is not None:
            check_name(args.name)
        config = cli.configured(args, cfg.preset(args.preset or cfg.default_preset_name()))
        env_name = args.env or config.env.scene
        run = Run(args.runs_dir, args.name or f"{env_name}-{time.strftime('%Y%m%d-%H%M%S')}", lead)
    if env_name == "toy" and config.train.select_scene_seeds and "train.select_scene_seeds" in given:
        raise UsageError("--select-scene-seeds needs a scene env (suburban or urban), not toy")
    return config, env_name, run


def _progress(config: cfg.Config, start_steps: int):
    """The progress callback: a tqdm bar on a terminal, else a line every 30 s and per evaluation."""
    t = config.train
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=t.total_env_steps, initial=start_steps, unit="step", unit_scale=True, dynamic_ncols=True)
    last = [0.0]

    def show(rows: list[dict], points: list[dict] | None) -> None:
        row, point = rows[0], points and points[0]
        status = (f"sps={row['steps_per_s']:.0f} success={row['success_rate']:.2f} return={row['mean_return']:.2f} "
                  f"alpha={row['alpha']:.3f} critic={row['critic_loss']:.3g}")
        if bar is not None:
            bar.update(row["env_steps"] - bar.n)
            bar.set_postfix_str(status + (f" eval={point['success_rate']:.3f}" if point else ""), refresh=False)
            return
        if time.perf_counter() - last[0] >= 30.0:
            print(f"[{row['env_steps']}/{t.total_env_steps} steps, {row['wall_clock_s']:.0f}s] {status}", flush=True)
            last[0] = time.perf_counter()
        if point:
            print(f"[eval at {point['env_steps']} steps, {point['wall_clock_s']:.0f}s] deterministic success "
                  f"{point['success_rate']:.3f} over {t.eval_during_episodes} episodes", flush=True)

    def guarded(rows: list[dict], points: list[dict] | None) -> None:
        try:
            show(rows, points)
        except OSError:  # the terminal is gone (SIGHUP): the run goes on to its checkpoint
            pass

    guarded.close = lambda: bar is not None and bar.close()
    return guarded


def run(args) -> int:
    import jax

    from xuav_jax.parallel import device_mesh, initialize_distributed
    from xuav_jax.sac.loop import Interrupted, NonFiniteError
    from xuav_jax.signals import exit_status

    initialize_distributed(args.coordinator_address, args.num_processes, args.process_id)
    mesh = device_mesh(args.devices)
    lead = jax.process_index() == 0
    config, env_name, run_ = resolve(args, lead)
    if args.result_json and not Path(args.result_json).resolve().parent.is_dir():
        raise UsageError(f"--result-json {args.result_json}: its folder does not exist")
    if args.result_json:
        writable_file(args.result_json, f"--result-json {args.result_json}")
    preset = args.preset or ("" if args.resume else cfg.default_preset_name())

    def opening(resuming: bool, meta) -> None:
        if lead and preset in RATE and not resuming:
            print(f"training {config.train.total_env_steps:,} env steps: about {config.train.total_env_steps / RATE[preset] / 60 + 1:.0f} "
                  f"minutes on this project's 2-core CPU; files in {run_.dir}/", flush=True)

    progress = _progress(config, 0)
    command = cli.command("xuav_jax.train", args)
    try:
        result = run_.train(config, env_name=env_name, resume="always" if args.resume else "never", mesh=mesh, progress_fn=progress if lead else None,
                            command=command, before_training=opening,
                            notify=lambda line: print(f"warning: {line}", file=sys.stderr))
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except Interrupted as e:
        print(f"\n{e}; continue with: python -m xuav_jax.train --name {run_.dir.name} --runs-dir {args.runs_dir} --resume "
              "(it ends with the policy the run would have given uninterrupted; recompiling counts toward --time-budget-s)",
              file=sys.stderr)
        return exit_status(e.signum)
    finally:
        progress.close()
    if not lead:
        return 0
    result["process_wall_clock_s"] = round(time.perf_counter() - PROCESS_START, 3)
    if args.result_json:
        atomic_write_bytes(args.result_json, (json.dumps(result, indent=2) + "\n").encode())
    rate = result["final_success_rate"]
    print(f"done: {result['env_steps']} env steps in {result['wall_clock_s']:.0f}s, final success rate "
          f"{'n/a' if rate is None else f'{rate:.2%}'} ({config.train.eval_episodes} episodes); results in {run_.dir}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status."""
    return cli.main(run, build_parser(), argv)


if __name__ == "__main__":
    from xuav_jax.machine import pin_cpu_numerics

    pin_cpu_numerics()  # before the first jax computation: XLA:CPU capped at AVX2, dots through Eigen (xuav_jax.machine)
    sys.exit(main())
