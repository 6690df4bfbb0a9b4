"""``python -m xuav_jax.release``: ship a trained policy and write the table of record.

    python -m xuav_jax.release ship --run runs/<name>     # the run's policy becomes the shipped one
    python -m xuav_jax.release table                      # Table I of the shipped policy, every row
    python -m xuav_jax.release seeds --preset cpu --seeds 0-7   # the recipe over seeds (xuav_jax.flight.seeds)
    python -m xuav_jax.release export --onnx policy.onnx  # the policy as an ONNX graph (xuav_jax.interop.onnx_export)

``ship`` copies the run's exported policy to ``xuav_jax/assets/policies/suburban_sac.*`` and
writes its card: the config tree, the preset and command that trained it, the env steps, the
training wall clock and device, the git commit, and the selection score that chose it.
``table`` evaluates a policy (default: the shipped one) and the fly-straight baseline on the
committed scenes and the unseen layouts 1-3 of both kinds (100 episodes each, seed 0), writes
``table.json`` and ``table.md`` (the paper's layout) and the committed scenes' top views to
``--out``, and, for the shipped policy, records every row's success rate in its card (unless
an env setting was changed: ``--set env.PATH=VALUE`` or ``--env.PATH V`` on every row).
``seeds`` takes every field of the config tree the same way (``--sac.batch_size 512``).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from xuav_jax import cli
from xuav_jax.flight.policy import default_policy
from xuav_jax.scenes.splits import TABLE_ROWS, UNSEEN_LAYOUTS

TABLE_OWN = {"env.scene": "the row", "env.scene_seed": "the row"}
"""the env fields each Table I row sets"""


def table_rows(checkpoint: str | None = None, episodes: int = 100, seed: int = 0, scene_seeds=UNSEEN_LAYOUTS,
               straight: bool = True, out_dir: Path | None = None, quiet: bool = True, log=print, env=None) -> list[dict]:
    """Table I rows: per scene kind, the committed scene then ``scene_seeds``; the SAC policy and,
    with ``straight``, the baseline.  Recordings and top views go under ``out_dir`` (default runs/table).
    ``env``: the ``EnvConfig`` every row flies, its scene and layout set by the row (default: the defaults)."""
    import dataclasses

    from xuav_jax.flight.table import evaluate, format_table
    from xuav_jax.sim.env import EnvConfig

    out_dir = Path(out_dir or "runs/table")
    env = env or EnvConfig()
    rows = []
    for scene in ("suburban", "urban"):
        for scene_seed in (None, *scene_seeds):
            config = dataclasses.replace(env, scene=scene, scene_seed=scene_seed)
            for policy in ("sac", "straight") if straight else ("sac",):
                t0 = time.perf_counter()
                folder = out_dir / f"{scene}_{'committed' if scene_seed is None else scene_seed}"
                row = evaluate(config, episodes, seed, policy, checkpoint, folder, quiet=quiet, plot=scene_seed is None)
                row["wall_s_including_env_build_and_compile"] = round(time.perf_counter() - t0, 1)
                rows.append(row)
                log(format_table([row]).splitlines()[-1])
    return rows


_SHIP_HINT = "ship a finished run (python -m xuav_jax.train)"


def _finished_run(run: Path) -> tuple[dict, dict]:
    """``(result, policy card)`` of the finished training run in ``run``: a readable ``result.json``
    with what the card records, and a policy of this version that loads, matches its card and the
    env's sizes, passes the load check every policy load makes (finite, bounded weights:
    :func:`xuav_jax.sac.checkpoint.check_policy_params`) and gives finite actions; else a
    ``UsageError`` naming the file."""
    import math

    import numpy as np

    from xuav_jax.flight.policy import numpy_forward
    from xuav_jax.sac.checkpoint import CheckpointError, load_policy_params
    from xuav_jax.sim import features

    for name in ("policy.msgpack", "policy.json", "result.json"):
        if not (run / name).is_file():
            raise cli.UsageError(f"{run / name} does not exist: {_SHIP_HINT}")
    path = run / "result.json"
    try:
        result = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise cli.UsageError(f"{path} is not readable JSON ({type(e).__name__}): {_SHIP_HINT}") from None
    if not isinstance(result, dict):
        raise cli.UsageError(f"{path} is not a training result: {_SHIP_HINT}")
    missing = [k for k in ("wall_clock_s", "env_steps", "device", "final_success_rate") if k not in result]
    if missing:
        raise cli.UsageError(f"{path} has no {', '.join(missing)}: not the result of a finished run; {_SHIP_HINT}")

    def number(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    rate = result["final_success_rate"]
    bad = [k for k, ok in (("wall_clock_s", number(result["wall_clock_s"]) and result["wall_clock_s"] >= 0),
                           ("env_steps", isinstance(result["env_steps"], int) and result["env_steps"] > 0),
                           ("device", isinstance(result["device"], str)),
                           ("final_success_rate", rate is None or (number(rate) and 0 <= rate <= 1))) if not ok]
    if bad:
        raise cli.UsageError(f"{path} has an invalid {', '.join(bad)}: {_SHIP_HINT}")
    try:
        # the shipped policy flies the default env: its contract (5 x 5 grid, 20 m, ...)
        params, card = load_policy_params(run / "policy", action_size=features.NUM_ACTIONS, contract=features.Contract())
    except CheckpointError as e:
        raise cli.UsageError(f"{e}: {_SHIP_HINT}") from None
    import jax

    try:  # the load checked every number (finite, bounded); the layers must also chain
        action = numpy_forward(jax.device_get(params), np.zeros((1, features.DEFAULT_LAYOUT.num_features), np.float32))
        works = action.shape == (1, features.NUM_ACTIONS) and bool(np.isfinite(action).all())
    except (KeyError, TypeError, ValueError):
        works = False
    if not works:
        raise cli.UsageError(f"policy {run / 'policy.msgpack'} is corrupt (its layers do not fit together): {_SHIP_HINT}")
    chosen = result.get("policy_env_steps")
    if chosen is not None and card.get("env_steps") is not None and chosen != card["env_steps"]:
        raise cli.UsageError(f"{run / 'policy.json'} is of env step {card['env_steps']} but {path} chose the policy of "
                             f"env step {chosen}: the policy is not this run's; {_SHIP_HINT}")
    return result, card


def ship(run: Path, trained_by: str, commit: str | None = None, target: Path | None = None, preset: str = "cpu") -> dict:
    """Copy ``run``'s policy to the shipped policy (``target``, default the package's) with its card,
    once :func:`_finished_run` has checked it and the target is writable."""
    from xuav_jax.files import atomic_write_bytes

    result, card = _finished_run(run)
    target = Path(target or default_policy())
    weights, card_path = target.with_suffix(".msgpack"), target.with_suffix(".json")
    cli.writable_file(weights)
    cli.writable_file(card_path)
    commit = commit or _git_commit()
    card.update({
        "trained_by": trained_by, "preset": preset, "training_commands": result.get("commands"), "git_commit": commit,
        "training_wall_clock_s": result["wall_clock_s"], "training_env_steps": result["env_steps"],
        "device": result["device"],
        "success_rates": {"suburban training layouts, final evaluation": result["final_success_rate"]},
    })
    target.parent.mkdir(parents=True, exist_ok=True)
    cli.remove_stale_temps(weights, card_path)
    atomic_write_bytes(weights, (run / "policy.msgpack").read_bytes())
    card["weights"] = weights.name
    atomic_write_bytes(card_path, (json.dumps(card, indent=2) + "\n").encode())
    return card


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent)
        return out.stdout.strip() or "unknown"
    except OSError:
        return "unknown"


def build_parser() -> cli.OneLineParser:
    from xuav_jax import config as cfg

    p = cli.OneLineParser(prog="python -m xuav_jax.release", description=__doc__.split("\n\n")[0].strip("`"))
    sub = p.add_subparsers(dest="command", required=True, parser_class=cli.OneLineParser)
    s = sub.add_parser("ship", help="make a finished run's policy the shipped one")
    s.add_argument("--run", required=True, help="run folder holding policy.msgpack, policy.json, result.json")
    s.add_argument("--trained-by", default="make train", help="the command that made the run, for the card")
    s.add_argument("--commit", default=None, help="commit the run was trained at (default: HEAD now)")
    s.add_argument("--preset", default="cpu", help="the preset the run was trained with, for the card (default cpu)")
    t = sub.add_parser("table", help="Table I of a policy on every row")
    t.add_argument("--checkpoint", default=None, help="policy (default: the shipped one; its card records the rows)")
    t.add_argument("--episodes", type=cli.episodes, default=100, help="episodes per row")
    t.add_argument("--seed", type=cli.seed, default=0, help="goal/heading seed")
    t.add_argument("--out", default="results", help="folder for table.json, table.md and the top views")
    t.add_argument("--tag", default="", help="file names table_<tag>.*; another policy's table")
    t.add_argument("--no-straight", action="store_true", help="skip the fly-straight baseline rows")
    cli.add_config_arguments(t, cfg.Config(), own=TABLE_OWN)
    r = sub.add_parser("seeds", help="a recipe as a distribution: train seeds in one program, every Table I row for each")
    r.add_argument("--preset", default="cpu", help="the recipe: a preset of xuav_jax.config (cpu, gpu; default cpu)")
    r.add_argument("--seeds", type=cli.seed_list, default=list(range(8)), help="training seeds, e.g. 0-7 (default) or 0,3,5")
    r.add_argument("--episodes", type=cli.episodes, default=100, help="episodes per Table I row (default 100)")
    r.add_argument("--rows", choices=("all", "committed"), default="all",
                   help="Table I rows to score: all eight (default) or the two committed scenes (a quick look)")
    r.add_argument("--name", default=None, help="run folder name under --runs-dir (default seeds-<preset>); a folder "
                                                "holding a checkpoint of the same recipe and seeds is resumed")
    r.add_argument("--runs-dir", default="runs", help="folder holding the run folders (default: runs)")
    r.add_argument("--out", default=None, help="output stem (default results/seeds_<preset>_recipe)")
    cli.add_config_arguments(r, cfg.Config(), prefixes=(), own={"train.seed": "--seeds"}, presets=cfg.PRESETS)
    u = sub.add_parser("runs", help="a recipe as the distribution users get: every Table I row for each finished make train --seed s run")
    u.add_argument("runs", nargs="+", metavar="RUN", help="finished run folders of one recipe (python -m xuav_jax.train --seed s)")
    u.add_argument("--episodes", type=cli.episodes, default=100, help="episodes per Table I row (default 100)")
    u.add_argument("--out", default="results/make_train_seeds", help="output stem (default results/make_train_seeds)")
    e = sub.add_parser("export", help="the deterministic policy as an ONNX graph, for runtimes without Python or JAX")
    e.add_argument("--onnx", required=True, metavar="PATH", help="the .onnx file to write")
    e.add_argument("--policy", default=None, metavar="PATH", help="policy .msgpack with its card (default: the shipped one)")
    return p


def run_seeds(args) -> int:
    """``release seeds``: parse -> :class:`xuav_jax.sac.run.Run` (every check, the lock) -> :func:`xuav_jax.flight.seeds.run_seeds`."""
    from xuav_jax import config as cfg
    from xuav_jax import tree
    from xuav_jax.flight.seeds import markdown
    from xuav_jax.flight.seeds import run_seeds as train_and_score
    from xuav_jax.sac.loop import Interrupted, NonFiniteError
    from xuav_jax.sac.run import Run
    from xuav_jax.signals import exit_status

    config = cli.configured(args, cfg.preset(args.preset))
    if not any(o.split("=")[0].strip() == "train.time_budget_s" for o in args.overrides):
        # the preset's wall-clock cap is sized for one seed; the seeds run the step budget
        config = tree.replace(config, "train.time_budget_s", 0.0)
    run = Run(args.runs_dir, args.name or f"seeds-{args.preset}")
    out = Path(args.out or Path("results") / f"seeds_{args.preset}_recipe")
    cli.writable_file(out.with_suffix(".json"))
    command = cli.command("xuav_jax.release", args)
    rows = TABLE_ROWS if args.rows == "all" else tuple(r for r in TABLE_ROWS if r[1] is None)
    try:
        result = train_and_score(config, args.preset, args.overrides, args.seeds, args.episodes, run, out, command,
                                 rows=rows, log=lambda line: print(line, flush=True))
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except Interrupted as e:
        print(f"\n{e}; the same command resumes it (it ends with the policies of the uninterrupted run)", file=sys.stderr)
        return exit_status(e.signum)
    print(markdown(result))
    return 0


def run(args) -> int:
    if args.command == "seeds":
        return run_seeds(args)
    if args.command == "runs":
        from xuav_jax.flight.run_seeds_table import score_runs
        from xuav_jax.flight.seeds import markdown

        out = Path(args.out)
        cli.writable_folder(out.parent)
        result = score_runs([Path(r) for r in args.runs], args.episodes, out, cli.command("xuav_jax.release", args),
                            log=lambda line: print(line, flush=True))
        print(markdown(result))
        return 0
    if args.command == "export":
        from xuav_jax.interop.onnx_export import export

        out = cli.writable_file(Path(args.onnx))  # before any work: export writes it whole, or nothing
        cli.remove_stale_temps(out)
        done = export(args.policy, out)
        print(f"wrote {done['onnx']} ({done['bytes']:,} bytes): the deterministic policy of {done['policy']} "
              f"(sha256 {done['policy_sha256'][:12]}); inputs, outputs and units in its metadata and docs/interop.md")
        return 0
    if args.command == "ship":
        card = ship(Path(args.run), args.trained_by, args.commit, preset=args.preset)
        print(f"shipped {args.run} -> {default_policy()} (final success {card['success_rates']})")
        return 0
    from xuav_jax.config import Config
    from xuav_jax.flight.table import format_table
    from xuav_jax.files import atomic_write_bytes

    env = cli.configured(args, Config()).env
    record = args.checkpoint is None and not args.overrides  # the card records the shipped policy's own table
    if args.checkpoint and not Path(args.checkpoint).is_file():
        raise cli.UsageError(f"checkpoint {args.checkpoint} does not exist")
    if args.tag and (not all(c.isalnum() or c in "-_." for c in args.tag) or args.tag.startswith(".")):
        raise cli.UsageError(f"--tag must be letters, digits, '-', '_' or '.' (not first), got {args.tag!r}")
    # every output checked before the first evaluation; made once the rows are in
    out = cli.writable_folder(Path(args.out))
    runs = cli.writable_folder(Path("runs") / ("table" + (f"_{args.tag}" if args.tag else "")))
    card_path = default_policy().with_suffix(".json")
    if record:
        cli.writable_file(card_path, f"the shipped policy's card {card_path} (pass --checkpoint for a table alone)")
    stem = "table" + (f"_{args.tag}" if args.tag else "")
    rows = table_rows(args.checkpoint, args.episodes, args.seed, straight=not args.no_straight, out_dir=runs, quiet=True,
                      env=env)
    command = cli.command("xuav_jax.release", args)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise cli.UsageError(f"cannot write to {out}: {e.strerror}") from None
    copies = {runs / f"{scene}_committed" / f"topview{tag}.png": out / f"topview_{scene}{tag}{'_' + args.tag if args.tag else ''}.png"
              for scene in ("suburban", "urban") for tag in ("", "_straight")}
    cli.remove_stale_temps(out / f"{stem}.json", out / f"{stem}.md", *copies.values())
    atomic_write_bytes(out / f"{stem}.json", (json.dumps({"command": command, "rows": rows}, indent=2) + "\n").encode())
    atomic_write_bytes(out / f"{stem}.md", ("```\n" + format_table(rows) + "\n```\n").encode())
    for src, dst in copies.items():
        if src.is_file():
            atomic_write_bytes(dst, src.read_bytes())
    if record:  # the shipped policy's card records what it scored
        card = json.loads(card_path.read_text())
        card.setdefault("success_rates", {}).update({f"table {r['label']}": r["success_rate"] for r in rows if r["policy"] == "sac"})
        card["table_command"] = command
        cli.remove_stale_temps(card_path)
        atomic_write_bytes(card_path, (json.dumps(card, indent=2) + "\n").encode())
    print("\n" + format_table(rows))
    return 0


def main(argv: list[str] | None = None) -> int:
    return cli.main(run, build_parser(), argv)


if __name__ == "__main__":
    from xuav_jax.machine import pin_cpu_numerics

    pin_cpu_numerics()  # before the first jax computation, as make train (xuav_jax.machine)
    sys.exit(main())
