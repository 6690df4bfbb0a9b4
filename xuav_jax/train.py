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
What the run folder holds: :mod:`xuav_jax.sac.run_folder`.

Exit status: 0 done, 2 bad input (one line on stderr), 1 a non-finite loss or parameter
stopped the run (the last good checkpoint is kept), 130 / 143 stopped by SIGINT / SIGTERM: once
the first training call has ended after the current call, with a checkpoint (``--resume``
continues); before that at once, removing the run folder it made (:mod:`xuav_jax.signals`).
A failure before the first call has ended leaves no run folder either.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from xuav_jax import cli, tree
from xuav_jax import config as cfg
from xuav_jax.scenes.layout import SCENE_KINDS

PROCESS_START = time.perf_counter()
RATE = {"cpu": 1150.0}
"""env-steps/s of a preset's training on its machine, evaluations included, for the estimate
printed up front (2-core CPU: 720k env steps in 623 s, results/train_cpu_720k.json)"""
RESUMABLE_CHANGES = ("train.time_budget_s", "train.checkpoint_every_s")
"""what a resume may change: neither changes the policy the run ends with"""
REPLACED = {
    "--random-start-near": "--start-clearance-max M --start-facing-obstacle",
    "--eval-every-s": "--eval-every-steps N (evaluations follow env steps, so runs reproduce)",
}
"""flags that were renamed or removed, and what to use instead"""


def _toy(text: str) -> str:
    """argparse type of ``--env``: the toy env; a scene kind is ``--scene`` now."""
    if text == "toy":
        return text
    if text in SCENE_KINDS:
        raise argparse.ArgumentTypeError(f"--env {text} is replaced by --scene {text} (--env names the toy env only)")
    raise argparse.ArgumentTypeError(f"--env takes only 'toy' (a scene: --scene {'|'.join(SCENE_KINDS)}), got {text!r}")


def build_parser() -> argparse.ArgumentParser:
    """Run options, then one flag per leaf of the config tree (by path, and by name where unique)."""
    p = cli.OneLineParser(prog="python -m xuav_jax.train", usage="python -m xuav_jax.train [options] (--help lists every config field)",
                          description="Train SAC on the UAV navigation env (or the toy env). Config flags default to the preset's values.")
    run = p.add_argument_group("run")
    run.add_argument("--env", type=_toy, default=None, metavar="toy",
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


def _run_dir(args) -> Path:
    """``<runs-dir>/<name>``; ``UsageError`` for a name that would leave the runs folder."""
    name = args.name
    if name is not None and (not name or name in (".", "..") or "/" in name or "\\" in name or name.startswith(".")):
        raise cli.UsageError(f"--name {name!r} must be a plain folder name inside --runs-dir (no '/', not starting with '.')")
    return Path(args.runs_dir) / name if name else None


def resolve(args, lead: bool = True) -> tuple[cfg.Config, str, Path]:
    """The run's config, env name and folder from parsed args (raises ``UsageError``/``ConfigError``)."""
    from xuav_jax.sac.checkpoint import read_checkpoint_meta

    given = {a.partition("=")[0].strip() for a in args.overrides}
    run_dir = _run_dir(args)
    if args.resume:
        if run_dir is None:
            raise cli.UsageError("--resume needs --name of the run to continue")
        if args.preset is not None:
            raise cli.UsageError("--preset cannot be combined with --resume (the run keeps its config; override single fields instead)")
        if not (run_dir / "checkpoint.msgpack").is_file():
            raise cli.UsageError(f"no checkpoint to resume at {run_dir / 'checkpoint.msgpack'}")
        meta = read_checkpoint_meta(run_dir / "checkpoint.msgpack")
        try:
            base = cfg.from_dict(meta["config"])
        except (KeyError, TypeError, tree.ConfigError) as e:
            raise cli.UsageError(f"checkpoint {run_dir / 'checkpoint.msgpack'} has an unreadable config ({e}); "
                                 "it was written by another version") from None
        env_name = args.env or meta.get("env", base.env.scene)
        config = cli.configured(args, base)
    else:
        base = cfg.preset(args.preset or cfg.default_preset_name())
        config = cli.configured(args, base)
        env_name = args.env or config.env.scene
        run_dir = run_dir or Path(args.runs_dir) / f"{env_name}-{time.strftime('%Y%m%d-%H%M%S')}"
        if lead and (run_dir / "checkpoint.msgpack").exists():
            raise cli.UsageError(f"{run_dir} already holds a run; pass --resume to continue it or choose another --name")
    if args.resume:
        changed = [leaf.path for leaf in tree.leaves(config)
                   if leaf.path not in RESUMABLE_CHANGES and leaf.value != tree.get(base, leaf.path)]
        if changed:
            raise cli.UsageError(f"--resume continues the run's recipe; {', '.join(changed)} would change it "
                                 f"(only {', '.join(RESUMABLE_CHANGES)} may): start a new run instead")
    if env_name == "toy" and config.train.select_scene_seeds and "train.select_scene_seeds" in given:
        raise cli.UsageError("--select-scene-seeds needs a scene env (suburban or urban), not toy")
    return config, env_name, run_dir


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

    show.close = lambda: bar is not None and bar.close()
    return show


def run(args) -> int:
    import jax

    from xuav_jax.parallel import device_mesh, initialize_distributed
    from xuav_jax.sac import loop
    from xuav_jax.sac.loop import Interrupted, NonFiniteError, run_training
    from xuav_jax.sac.training import check_split
    from xuav_jax.signals import exit_status

    initialize_distributed(args.coordinator_address, args.num_processes, args.process_id)
    mesh = device_mesh(args.devices)
    lead = jax.process_index() == 0
    config, env_name, run_dir = resolve(args, lead)
    check_split(config.train, config.sac, mesh.size)
    from xuav_jax.sac.replay import check_replay_fits
    from xuav_jax.sim.features import NUM_ACTIONS

    check_replay_fits(config.train.replay_capacity // mesh.size, 1, config.env.camera.layout.num_features, NUM_ACTIONS,
                      mesh.devices.flat[0])
    if args.result_json and not Path(args.result_json).resolve().parent.is_dir():
        raise cli.UsageError(f"--result-json {args.result_json}: its folder does not exist")
    if args.result_json:
        cli.writable_file(args.result_json, f"--result-json {args.result_json}")
    if lead:  # made by the run once the env is built; removed again if it ends before its first call
        cli.writable_folder(run_dir, f"the run folder {run_dir}")
    env, select_env, selection_name = loop.make_environments(env_name, config)
    preset = args.preset or ("" if args.resume else cfg.default_preset_name())
    if lead and preset in RATE and not args.resume:
        print(f"training {config.train.total_env_steps:,} env steps: about {config.train.total_env_steps / RATE[preset] / 60 + 1:.0f} "
              f"minutes on this project's 2-core CPU; files in {run_dir}/", flush=True)
    progress = _progress(config, 0)
    command = cli.command("xuav_jax.train", args)
    try:
        result = run_training(env, config, run_dir, env_name=env_name, select_env=select_env, selection_name=selection_name,
                              resume=args.resume, mesh=mesh, progress_fn=progress if lead else None, command=command)
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except Interrupted as e:
        print(f"\n{e}; continue with: python -m xuav_jax.train --name {run_dir.name} --runs-dir {args.runs_dir} --resume "
              "(it ends with the policy the run would have given uninterrupted; recompiling counts toward --time-budget-s)",
              file=sys.stderr)
        return exit_status(e.signum)
    finally:
        progress.close()
    if not lead:
        return 0
    result["process_wall_clock_s"] = round(time.perf_counter() - PROCESS_START, 3)
    if args.result_json:
        import json

        from xuav_jax.files import atomic_write_bytes

        atomic_write_bytes(args.result_json, (json.dumps(result, indent=2) + "\n").encode())
    rate = result["final_success_rate"]
    print(f"done: {result['env_steps']} env steps in {result['wall_clock_s']:.0f}s, final success rate "
          f"{'n/a' if rate is None else f'{rate:.2%}'} ({config.train.eval_episodes} episodes); results in {run_dir}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    for old, new in REPLACED.items():
        if any(a == old or a.startswith(old + "=") for a in argv):
            print(f"error: {old} is replaced by {new} (see --help)", file=sys.stderr)
            return 2
    return cli.main(run, build_parser(), argv)


if __name__ == "__main__":
    from xuav_jax.machine import pin_cpu_numerics

    pin_cpu_numerics()  # before the first jax computation: XLA:CPU capped at AVX2, dots through Eigen (xuav_jax.machine)
    sys.exit(main())
