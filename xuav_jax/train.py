"""``make train``: train the SAC navigation policy and write everything under ``runs/<name>/``.

    python -m xuav_jax.train                          # suburban scene, preset from the backend
    python -m xuav_jax.train --env toy --num-envs 8   # any config field can be overridden
    python -m xuav_jax.train --name NAME --resume     # continue a killed run
    python -m xuav_jax.train --help                   # every field, with its cpu/gpu preset value
    python -m xuav_jax.train --devices 2              # data-parallel over 2 devices (default: all)

Several hosts: start one process per host with ``--coordinator-address HOST:PORT
--num-processes P --process-id I`` (or ``JAX_COORDINATOR_ADDRESS``, ``JAX_NUM_PROCESSES``,
``JAX_PROCESS_ID``); training then spans every host's devices and only process 0 writes files.

``runs/<name>/`` gets: ``checkpoint.msgpack`` (atomic, periodic and final), ``config.json``,
``progress.csv`` and TensorBoard event files (one row/point per jitted call),
``policy.msgpack`` + ``policy.json`` (the exported policy), ``success_vs_time.png`` and
``result.json`` (curve, ``final_success_rate`` from a deterministic evaluation, wall clock,
env steps, device, command).  Only process 0 writes; the global env count and batch are the
config's, split over the devices (see ``xuav_jax.sac.training``).

Exit status: 0 done, 2 bad input (one line on stderr), 1 a non-finite loss or parameter
stopped the run (the last good checkpoint is kept), 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import io
import json
import math
import os
import shlex
import sys
import tempfile
import time
import typing
from pathlib import Path

from xuav_jax.sac import config as cfg

PROCESS_START = time.perf_counter()  # the result also reports wall clock from process start

ENVS = ("suburban", "urban", "toy")
CHECKPOINT = "checkpoint.msgpack"
CSV_FIELDS = (
    "iteration", "env_steps", "updates", "wall_clock_s", "steps_per_s", "episodes", "success_rate",
    "crash_rate", "out_of_bounds_rate", "time_limit_rate", "mean_return", "mean_length", "alpha",
    "critic_loss", "actor_loss", "alpha_loss", "entropy", "q_mean", "replay_size",
)  # fmt: skip


class UsageError(Exception):
    """Bad input a user can fix: reported as one line, exit status 2."""


class NonFiniteError(Exception):
    """A loss or parameter went NaN/inf: the run stops, the last good checkpoint stays."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line instead of usage + error
        raise UsageError(f"{message} (see --help)")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def build_parser() -> argparse.ArgumentParser:
    """CLI flags: run options, then one flag per ``TrainConfig``/``SACConfig`` field."""
    p = _Parser(
        prog="python -m xuav_jax.train",
        description="Train SAC on the UAV navigation env (or the toy env). Config flags default to the preset's values.",
    )
    run = p.add_argument_group("run")
    run.add_argument("--env", choices=ENVS, default=None, help="environment: a scene or the toy env (default: suburban, or the resumed run's)")
    run.add_argument("--preset", default=None, help=f"hyperparameter preset: {', '.join(cfg.PRESETS)} (default: from jax.default_backend())")
    run.add_argument("--name", default=None, help="run name; files go to <runs-dir>/<name>/ (default: <env>-<date>-<time>)")
    run.add_argument("--runs-dir", default="runs", help="folder holding the run folders (default: runs)")
    run.add_argument("--resume", action="store_true", help="continue run --name from its checkpoint (its config, plus any flags given)")
    run.add_argument("--result-json", default=None, help="also copy result.json to this path")
    run.add_argument("--devices", type=int, default=None, metavar="N",
                     help="split envs, replay and batches over N devices (default: all devices of all processes)")
    dist = p.add_argument_group("several hosts (each process calls jax.distributed.initialize)")
    dist.add_argument("--coordinator-address", default=None, metavar="HOST:PORT",
                      help="process 0's address and a free port (default: $JAX_COORDINATOR_ADDRESS)")
    dist.add_argument("--num-processes", type=int, default=None, metavar="P", help="processes in the run (default: $JAX_NUM_PROCESSES)")
    dist.add_argument("--process-id", type=int, default=None, metavar="I", help="this process, 0..P-1 (default: $JAX_PROCESS_ID)")

    group = p.add_argument_group("config (TrainConfig, SACConfig)")
    cpu, gpu = cfg.PRESETS["cpu"], cfg.PRESETS["gpu"]
    for name, kind, doc in cfg.flat_fields():
        a, b = cfg.get_flat(cpu, name), cfg.get_flat(gpu, name)
        shown = f"{a}" if a == b else f"cpu {a}, gpu {b}"
        kwargs = dict(default=argparse.SUPPRESS, help=f"{doc} [{shown}]", dest=name)
        if kind is bool:
            group.add_argument(_flag(name), action=argparse.BooleanOptionalAction, **kwargs)
        elif typing.get_origin(kind) is tuple:
            group.add_argument(_flag(name), type=int, nargs="*", metavar="N", **kwargs)
        else:
            group.add_argument(_flag(name), type=kind, metavar="N" if kind is int else "X", **kwargs)
    return p


def make_environment(name: str, config: "cfg.TrainConfig | None" = None):
    """The env named on the command line (the navigation env is imported lazily), with the
    layouts and starts of ``config`` (see :class:`xuav_jax.sac.config.TrainConfig`)."""
    config = config or cfg.TrainConfig()
    if name == "toy":
        from xuav_jax.sac.toy import PointToTarget

        return PointToTarget()
    try:
        from xuav_jax.env import make_env
    except ModuleNotFoundError as e:
        if e.name != "xuav_jax.env":
            raise
        raise UsageError("the navigation environment xuav_jax.env is not available in this checkout; use --env toy") from None
    near = {"start_clearance_max": config.random_start_near, "start_facing_obstacle": True} if config.random_start_near > 0 else {}
    return make_env(name, layouts=config.layouts, random_start_prob=config.random_start_prob,
                    near_goal_start_prob=config.near_goal_start_prob, **near)


def _check_writable(run_dir: Path) -> None:
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=run_dir):
            pass
    except OSError as e:
        raise UsageError(f"cannot write the run folder {run_dir}: {e.strerror or e}") from None


def _read_csv(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _write_csv(path: Path, rows: list[dict]) -> None:
    from xuav_jax.sac.checkpoint import atomic_write_bytes

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_bytes(path, buf.getvalue().encode())


def _curve(rows: list[dict]) -> dict:
    """Success rate of the episodes finished in each call vs env steps and seconds."""
    keep = [r for r in rows if r.get("success_rate") not in ("", None, "nan")]
    return {
        "env_steps": [int(r["env_steps"]) for r in keep],
        "wall_clock_s": [round(float(r["wall_clock_s"]), 3) for r in keep],
        "success_rate": [float(r["success_rate"]) for r in keep],
    }


def _plot(curve: dict, path: Path, title: str, evals: list[dict] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    seconds, rates = curve["wall_clock_s"], curve["success_rate"]
    scale, unit = (60.0, "min") if seconds and seconds[-1] > 120 else (1.0, "s")
    t = [x / scale for x in seconds]
    k = max(1, len(rates) // 25)
    if k > 1:  # a running mean so the trend reads through the per-call noise
        ax.plot(t, rates, lw=0.8, alpha=0.4, label="per log point")
        windows = [rates[max(0, i - k + 1) : i + 1] for i in range(len(rates))]
        smooth = [sum(w) / len(w) for w in windows]
        ax.plot(t, smooth, lw=2, label=f"running mean of {k}")
        ax.legend(loc="lower right")
    else:
        ax.plot(t, rates, lw=1.5, marker=".")
    if evals:
        ax.plot([p["wall_clock_s"] / scale for p in evals], [p["success_rate"] for p in evals], "s-", color="k",
                ms=5, lw=1.2, label="deterministic evaluation")
        ax.legend(loc="lower right")
    ax.set_xlabel(f"wall clock ({unit})")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _evaluate_during(env, trainer, ts, config, env_steps: int, wall_clock: float) -> dict:
    """Deterministic success on ``eval_during_episodes`` episodes (seeds apart from the final eval's)
    of ``env``: the training env, or the validation layouts of ``select_scene_seeds``."""
    import jax

    from xuav_jax.sac.networks import policy_apply
    from xuav_jax.sac.training import evaluate_policy

    key = jax.random.fold_in(jax.random.PRNGKey(config.seed), 0xE7A1)
    # host copies: the evaluation runs on this process's first device, not across the mesh
    out = evaluate_policy(env, policy_apply, trainer.policy_params(jax.device_get(ts)), config.eval_during_episodes, key)
    return {"env_steps": env_steps, "wall_clock_s": round(wall_clock, 3), "success_rate": float(out["success_rate"])}


def _ratio(num: float, den: float) -> float:
    return num / den if den > 0 else float("nan")


def run_training(
    env,
    config: cfg.TrainConfig,
    run_dir: str | os.PathLike,
    *,
    env_name: str,
    resume: bool = False,
    result_json: str | os.PathLike | None = None,
    command: str = "",
    progress: bool = True,
    mesh=None,
    select_env=None,
) -> dict:
    """Train (or continue) a run in ``run_dir`` and return the result dict.

    ``mesh``: the devices to train on (``xuav_jax.parallel.device_mesh``; default one device).
    ``select_env``: the env the evaluations during training fly to pick the best policy
    (``xuav_jax.env.make_tiled_env`` of the validation layouts; default ``env``).
    With several processes every process runs this; only process 0 writes files, evaluates
    and reports, and its clock decides when to stop.  Raises ``CheckpointError`` for a bad
    checkpoint on ``resume`` and ``NonFiniteError`` when a loss or parameter stops being
    finite (nothing is saved after that point).
    """
    import jax

    from xuav_jax.sac import checkpoint as ckpt
    from xuav_jax.sac.networks import policy_apply
    from xuav_jax.sac.training import evaluate_policy, make_trainer

    lead = jax.process_index() == 0  # the one process that writes
    run_dir = Path(run_dir)
    if lead:
        run_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = run_dir / CHECKPOINT
    csv_path = run_dir / "progress.csv"
    obs_size, action_size = int(env.observation_size), int(env.action_size)
    if resume:  # fail on a wrong checkpoint before compiling anything
        ckpt.read_checkpoint_meta(ckpt_path, obs_size, action_size)
    trainer = make_trainer(env, config, mesh)
    ts = trainer.init(jax.random.PRNGKey(config.seed))
    extra = lambda: {"env": env_name, "wall_clock_s": wall_clock}  # noqa: E731

    if resume:  # every process reads the checkpoint (a shared folder)
        ts, meta = ckpt.load_checkpoint(ckpt_path, ts, obs_size, action_size)
        wall_clock = float(meta.get("wall_clock_s", 0.0))
        # log rows written after the checkpoint describe progress that was lost; drop them
        rows = [r for r in _read_csv(csv_path) if int(r["env_steps"]) <= int(ts.env_steps)]
    else:
        wall_clock = 0.0
        rows = []
        if lead:
            ckpt.save_checkpoint(ckpt_path, ts, config, obs_size, action_size, extra())
    if lead:
        _write_csv(csv_path, rows)
        (run_dir / "config.json").write_text(json.dumps({"env": env_name, **cfg.to_dict(config)}, indent=2) + "\n")

    from tensorboardX import SummaryWriter

    writer = SummaryWriter(str(run_dir)) if lead else None
    ts, env_state, buffer = trainer.reset(ts)
    steps_per_call = config.num_envs * config.iterations_per_call
    env_steps = int(ts.env_steps)

    progress = progress and lead
    bar = None
    if progress and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=config.total_env_steps, initial=env_steps, unit="step", unit_scale=True, dynamic_ncols=True)
    t_start = time.perf_counter()
    t_prev = t_last_ckpt = t_last_log = t_last_eval = t_start
    evals: list[dict] = []  # deterministic evaluations during training (selection seeds)
    best = None
    if lead and resume and (run_dir / "evals.json").is_file() and (run_dir / "best_policy.json").is_file():
        evals = [p for p in json.loads((run_dir / "evals.json").read_text()) if p["env_steps"] <= env_steps]
        params, card = ckpt.load_policy_params(run_dir / "best_policy", obs_size, action_size)
        if card.get("env_steps", 0) <= env_steps:
            best = {"env_steps": card["env_steps"], "success_rate": card["selection_success_rate"], "params": params}
    wall0 = wall_clock
    # Evaluations start where the paper's do (the workspace centre), whatever training does.
    eval_env = env.fixed_start() if hasattr(env, "fixed_start") else env
    selection_name = getattr(select_env or env, "scene_name", env_name)
    if select_env is not None and config.select_scene_seeds:
        selection_name += f" (scene seeds {', '.join(str(x) for x in config.select_scene_seeds)})"

    def keep_going() -> bool:
        out_of_time = config.time_budget_s > 0 and wall_clock >= config.time_budget_s
        if jax.process_count() > 1:  # every process must make the same number of calls: process 0's clock rules
            import numpy as np
            from jax.experimental import multihost_utils

            out_of_time = bool(multihost_utils.broadcast_one_to_all(np.int32(out_of_time)))
        return env_steps < config.total_env_steps and not out_of_time

    try:
        with (csv_path.open("a", newline="") if lead else contextlib.nullcontext()) as csv_file:
            csv_writer = csv.DictWriter(csv_file, fieldnames=CSV_FIELDS) if lead else None
            while keep_going():
                ts, env_state, buffer, s = trainer.train_call(ts, env_state, buffer)
                s = jax.device_get(s)
                now = time.perf_counter()
                if not bool(s["finite"]):  # the summary is replicated: every process stops here
                    last = ckpt.read_checkpoint_meta(ckpt_path) if lead else {"env_steps": "?"}
                    raise NonFiniteError(
                        f"non-finite loss or parameter in the call ending at env step {int(ts.env_steps)}; "
                        f"stopped, last good checkpoint {ckpt_path} (env step {last['env_steps']}) is kept"
                    )
                env_steps = int(ts.env_steps)
                wall_clock = wall0 + (now - t_start)
                if not lead:
                    continue
                episodes = float(s["episodes"])
                row = {
                    "iteration": int(ts.iteration),
                    "env_steps": env_steps,
                    "updates": int(ts.updates),
                    "wall_clock_s": round(wall_clock, 3),
                    "steps_per_s": round(steps_per_call / max(now - t_prev, 1e-9), 1),
                    "episodes": int(episodes),
                    "success_rate": _ratio(float(s["success"]), episodes),
                    "crash_rate": _ratio(float(s["crash"]), episodes),
                    "out_of_bounds_rate": _ratio(float(s["out_of_bounds"]), episodes),
                    "time_limit_rate": _ratio(float(s["time_limit"]), episodes),
                    "mean_return": _ratio(float(s["return_sum"]), episodes),
                    "mean_length": _ratio(float(s["length_sum"]), episodes),
                    **{k: float(s[k]) for k in ("alpha", "critic_loss", "actor_loss", "alpha_loss", "entropy", "q_mean")},
                    "replay_size": int(s["replay_size"]),
                }
                t_prev = now
                csv_writer.writerow(row)
                csv_file.flush()
                rows.append({k: str(v) for k, v in row.items()})
                for k, v in row.items():
                    if k not in ("iteration", "env_steps") and not (isinstance(v, float) and math.isnan(v)):
                        writer.add_scalar(k, v, env_steps)
                status = (
                    f"sps={row['steps_per_s']:.0f} success={row['success_rate']:.2f} return={row['mean_return']:.2f} "
                    f"alpha={row['alpha']:.3f} critic={row['critic_loss']:.3g} actor={row['actor_loss']:.3g}"
                )
                if bar is not None:
                    bar.update(env_steps - bar.n)
                    bar.set_postfix_str(status, refresh=False)
                elif progress and now - t_last_log >= 30.0:
                    print(f"[{env_steps}/{config.total_env_steps} steps, {wall_clock:.0f}s] {status}", flush=True)
                    t_last_log = now
                if config.eval_every_s > 0 and (now - t_last_eval >= config.eval_every_s
                                                or env_steps >= config.total_env_steps
                                                or (config.time_budget_s > 0 and wall_clock >= config.time_budget_s)):
                    point = _evaluate_during(select_env or eval_env, trainer, ts, config, env_steps, wall_clock)
                    t_last_eval = time.perf_counter()
                    t_prev = t_last_eval  # keep steps/s about training; the wall clock includes evaluations
                    wall_clock = wall0 + (t_last_eval - t_start)
                    evals.append(point)
                    if best is None or point["success_rate"] >= best["success_rate"]:
                        best = {**point, "params": jax.device_get(trainer.policy_params(jax.device_get(ts)))}
                        ckpt.export_policy(run_dir / "best_policy", best["params"], config, obs_size, action_size,
                                           {"env": env_name, "env_steps": env_steps, "selection_success_rate": point["success_rate"],
                                            "selection_env": selection_name})
                    ckpt.atomic_write_bytes(run_dir / "evals.json", (json.dumps(evals, indent=1) + "\n").encode())
                    if bar is None and progress:
                        print(f"[eval at {env_steps} steps, {wall_clock:.0f}s] deterministic success "
                              f"{point['success_rate']:.2f} over {config.eval_during_episodes} episodes", flush=True)
                if now - t_last_ckpt >= config.checkpoint_every_s:
                    ckpt.save_checkpoint(ckpt_path, ts, config, obs_size, action_size, extra())
                    t_last_ckpt = time.perf_counter()
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()

    if not lead:
        return {"env": env_name, "run_dir": str(run_dir), "final_success_rate": None, "env_steps": env_steps,
                "process_index": jax.process_index()}
    ckpt.save_checkpoint(ckpt_path, ts, config, obs_size, action_size, extra())
    policy_params = trainer.policy_params(jax.device_get(ts))
    if best is not None:  # ship the best evaluated policy, report it on fresh episodes below
        policy_params = jax.device_put(best["params"])
    final = None
    if config.eval_episodes > 0:
        key = jax.random.fold_in(jax.random.PRNGKey(config.seed), 0x5EED)  # same episodes on every call
        final = evaluate_policy(eval_env, policy_apply, policy_params, config.eval_episodes, key)
    final_success = None if final is None else final["success_rate"]
    chosen_steps = env_steps if best is None else int(best["env_steps"])
    card = {"env": env_name, "env_steps": chosen_steps, "final_success_rate": final_success}
    if best is not None:
        card.update(selection_env=selection_name, selection_success_rate=best["success_rate"],
                    selection_episodes=config.eval_during_episodes)
    ckpt.export_policy(run_dir / "policy", policy_params, config, obs_size, action_size, card)

    curve = _curve(rows)
    _plot(curve, run_dir / "success_vs_time.png", f"{env_name}: {run_dir.name}", evals)
    device = trainer.mesh.devices.flat[0]
    result = {
        "env": env_name,
        "run_dir": str(run_dir),
        "final_success_rate": final_success,
        "final_eval": final,
        "wall_clock_s": round(wall_clock, 3),
        "process_wall_clock_s": round(time.perf_counter() - PROCESS_START, 3),
        "env_steps": env_steps,
        "iterations": int(ts.iteration),
        "updates": int(ts.updates),
        "device": f"{device.platform}: {device.device_kind}",
        "devices": trainer.mesh.size,
        "processes": jax.process_count(),
        "command": command,
        "config": cfg.to_dict(config),
        "curve": curve,
        "eval_curve": {k: [p[k] for p in evals] for k in ("env_steps", "wall_clock_s", "success_rate")},
        "policy_env_steps": chosen_steps,
        "selection_env": selection_name if config.eval_every_s > 0 else None,
    }
    env_config = getattr(env, "config", None)
    if dataclasses.is_dataclass(env_config):  # the scene env's settings, its reward constants included
        result["env_config"] = dataclasses.asdict(env_config)
    text = json.dumps(result, indent=2) + "\n"
    (run_dir / "result.json").write_text(text)
    if result_json:
        Path(result_json).write_text(text)
    return result


def _resolve(args, lead: bool = True) -> tuple[cfg.TrainConfig, str, Path, bool]:
    """Config, env name, run folder and resume flag from parsed args (raises ``UsageError``).

    ``lead``: this is the process that writes the run folder (the others do not check it).
    """
    overrides = {name: getattr(args, name) for name, _, _ in cfg.flat_fields() if hasattr(args, name)}
    for name in ("actor_hidden", "critic_hidden", "select_scene_seeds"):
        if name in overrides:
            overrides[name] = tuple(overrides[name])
    runs_dir = Path(args.runs_dir)
    if args.resume:
        from xuav_jax.sac.checkpoint import read_checkpoint_meta

        if args.name is None:
            raise UsageError("--resume needs --name of the run to continue")
        if args.preset is not None:
            raise UsageError("--preset cannot be combined with --resume (the run keeps its config; override single fields instead)")
        run_dir = runs_dir / args.name
        if not (run_dir / CHECKPOINT).is_file():
            raise UsageError(f"no checkpoint to resume at {run_dir / CHECKPOINT}")
        meta = read_checkpoint_meta(run_dir / CHECKPOINT)
        try:
            base = cfg.from_dict(meta["config"])
        except (KeyError, TypeError, ValueError) as e:
            raise UsageError(f"checkpoint {run_dir / CHECKPOINT} has an unreadable config ({e})") from None
        env_name = args.env or meta.get("env", "suburban")
    else:
        name = args.preset or cfg.default_preset_name()
        try:
            base = cfg.preset(name)
        except ValueError as e:
            raise UsageError(str(e)) from None
        env_name = args.env or "suburban"
        run_dir = runs_dir / (args.name or f"{env_name}-{time.strftime('%Y%m%d-%H%M%S')}")
        if lead and (run_dir / CHECKPOINT).exists():
            raise UsageError(f"{run_dir} already holds a run; pass --resume to continue it or choose another --name")
    try:
        config = cfg.replace_flat(base, **overrides)
        cfg.validate(config)
    except ValueError as e:
        raise UsageError(str(e)) from None
    return config, env_name, run_dir, args.resume


def _devices(args):
    """Start ``jax.distributed`` if asked, then the mesh of ``--devices`` (raises ``UsageError``)."""
    from xuav_jax.parallel import DeviceError, device_mesh, initialize_distributed

    try:
        initialize_distributed(args.coordinator_address, args.num_processes, args.process_id)
        return device_mesh(args.devices)
    except DeviceError as e:
        raise UsageError(str(e)) from None


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status."""
    from xuav_jax.parallel import DeviceError
    from xuav_jax.sac.checkpoint import CheckpointError
    from xuav_jax.sac.training import check_split

    argv = sys.argv[1:] if argv is None else argv
    run_dir = None
    try:
        args = build_parser().parse_args(argv)
        mesh = _devices(args)
        import jax

        lead = jax.process_index() == 0
        config, env_name, run_dir, resume = _resolve(args, lead)
        try:
            check_split(config, mesh.size)
        except DeviceError as e:
            raise UsageError(f"{e} (--devices {mesh.size})") from None
        if lead:
            _check_writable(run_dir)
        if args.result_json and not Path(args.result_json).resolve().parent.is_dir():
            raise UsageError(f"--result-json {args.result_json}: its folder does not exist")
        env = make_environment(env_name, config)
        if env_name == "toy" and "select_scene_seeds" in vars(args):
            raise UsageError("--select-scene-seeds needs a scene env (suburban or urban), not toy")
        select_env = None
        if config.select_scene_seeds and config.eval_every_s > 0 and env_name != "toy":
            from xuav_jax.env import make_tiled_env

            select_env = make_tiled_env(env_name, config.select_scene_seeds)
        command = shlex.join(["python", "-m", "xuav_jax.train", *argv])
        result = run_training(
            env, config, run_dir, env_name=env_name, resume=resume, result_json=args.result_json, command=command,
            mesh=mesh, select_env=select_env,
        )
    except (UsageError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        hint = f"; continue with --name {run_dir.name} --resume" if run_dir is not None else ""
        print(f"\ninterrupted{hint}", file=sys.stderr)
        return 130
    if not lead:
        return 0
    rate = result["final_success_rate"]
    rate_text = "n/a" if rate is None else f"{rate:.2%}"
    print(
        f"done: {result['env_steps']} env steps in {result['wall_clock_s']:.0f}s, final success rate {rate_text} "
        f"({config.eval_episodes} episodes); results in {run_dir}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
