"""``python -m xuav_jax.release``: ship a trained policy and write the tables of record.

    python -m xuav_jax.release ship --run runs/<name>     # the run's policy becomes the shipped one
    python -m xuav_jax.release table                      # Table I of the shipped policy, every row
    python -m xuav_jax.release seeds --preset cpu --seeds 0-7   # the recipe over seeds, trained in one program
    python -m xuav_jax.release runs runs/cpu-seed0 runs/cpu-seed1   # the same table of make train --seed s runs
    python -m xuav_jax.release export --onnx policy.onnx  # the policy as an ONNX graph (xuav_jax.interop.onnx_export)
    python -m xuav_jax.release pages                      # the figure blocks of the README and docs/ from the result files

``ship`` copies the run's exported policy to ``xuav_jax/assets/policies/suburban_sac.*`` and
writes its card (:mod:`xuav_jax.release.ship`).  ``table`` evaluates a policy (default: the
shipped one) and the fly-straight baseline on the committed scenes and the unseen layouts 1-3
of both kinds (100 episodes each, seed 0), writes ``table.json`` and ``table.md`` (the paper's
layout) and the committed scenes' top views to ``--out``, and, for the shipped policy, records
every row's success rate in its card (unless an env setting was changed: ``--set
env.PATH=VALUE`` or ``--env.PATH V`` on every row; :mod:`xuav_jax.release.table`).  ``seeds``
and ``runs`` fly every seed's policy on the rows with the camera and env config it was trained
with (:mod:`xuav_jax.release.recipe`); ``seeds`` takes every field of the config tree the same
way (``--sac.batch_size 512``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from xuav_jax import cli
from xuav_jax import config as cfg
from xuav_jax.errors import UsageError
from xuav_jax.flight.policy import default_policy
from xuav_jax.flight.table import format_table
from xuav_jax.interop.onnx_export import export
from xuav_jax.files import atomic_write_bytes, remove_stale_temps, writable_file, writable_folder
from xuav_jax.release import pages, runs, seeds
from xuav_jax.release.recipe import ROWS, markdown
from xuav_jax.release.ship import ship
from xuav_jax.release.table import write_table
from xuav_jax.sac.loop import Interrupted, NonFiniteError
from xuav_jax.sac.run import Run
from xuav_jax.signals import exit_status

TABLE_OWN = {"env.scene": "the row", "env.scene_seed": "the row"}
"""the env fields each Table I row sets"""


def build_parser() -> cli.OneLineParser:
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
    r.add_argument("--rows", choices=tuple(ROWS), default="all",
                   help="Table I rows to score: all eight (default) or the two committed scenes (a quick look)")
    r.add_argument("--name", default=None, help="run folder name under --runs-dir (default seeds-<preset>); a folder "
                                                "holding a checkpoint of the same recipe and seeds is resumed")
    r.add_argument("--runs-dir", default="runs", help="folder holding the run folders (default: runs)")
    r.add_argument("--out", default=None, help="output stem (default results/seeds_<preset>_recipe)")
    cli.add_config_arguments(r, cfg.Config(), prefixes=(), own={"train.seed": "--seeds"}, presets=cfg.PRESETS)
    u = sub.add_parser("runs", help="a recipe as the distribution users get: every Table I row for each finished make train --seed s run")
    u.add_argument("runs", nargs="+", metavar="RUN", help="finished run folders of one recipe (python -m xuav_jax.train --seed s)")
    u.add_argument("--episodes", type=cli.episodes, default=100, help="episodes per Table I row (default 100)")
    u.add_argument("--rows", choices=tuple(ROWS), default="all",
                   help="Table I rows to score: all eight (default) or the two committed scenes (a quick look)")
    u.add_argument("--out", default="results/make_train_seeds", help="output stem (default results/make_train_seeds)")
    e = sub.add_parser("export", help="the deterministic policy as an ONNX graph, for runtimes without Python or JAX")
    e.add_argument("--onnx", required=True, metavar="PATH", help="the .onnx file to write")
    e.add_argument("--policy", default=None, metavar="PATH", help="policy .msgpack with its card (default: the shipped one)")
    m = sub.add_parser("pages", help="rewrite the figure blocks of the README and docs/ from the result files (xuav_jax.release.pages)")
    m.add_argument("--root", default=".", help="the repository (default: here)")
    return p


def _log(line: str) -> None:
    print(line, flush=True)


def _ship(args) -> int:
    target = default_policy()
    card = ship(Path(args.run), args.trained_by, args.commit, target=target, preset=args.preset)
    print(f"shipped {args.run} -> {target} (final success {card['success_rates']})")
    return 0


def _table(args) -> int:
    env = cli.configured(args, cfg.Config()).env
    record = args.checkpoint is None and not args.overrides  # the card records the shipped policy's own table
    rows = write_table(args.checkpoint, args.episodes, args.seed, Path(args.out), args.tag, not args.no_straight, env,
                       cli.command("xuav_jax.release", args), record, log=_log)
    print("\n" + format_table(rows))
    return 0


def _seeds(args) -> int:
    """parse -> :func:`xuav_jax.release.seeds.run_seeds` (:class:`xuav_jax.sac.run.Run`: every check, the lock) -> print."""
    config = cli.configured(args, cfg.preset(args.preset))
    run = Run(args.runs_dir, args.name or f"seeds-{args.preset}")
    out = Path(args.out or Path("results") / f"seeds_{args.preset}_recipe")
    writable_file(out.with_suffix(".json"))
    try:
        result = seeds.run_seeds(config, args.preset, args.overrides, args.seeds, args.episodes, run, out,
                                 cli.command("xuav_jax.release", args), rows=ROWS[args.rows], log=_log)
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except Interrupted as e:
        print(f"\n{e}; the same command resumes it (it ends with the policies of the uninterrupted run)", file=sys.stderr)
        return exit_status(e.signum)
    print(markdown(result, seeds.TRAINING))
    return 0


def _runs(args) -> int:
    out = Path(args.out)
    writable_folder(out.parent)
    result = runs.score_runs([Path(r) for r in args.runs], args.episodes, out, cli.command("xuav_jax.release", args),
                             rows=ROWS[args.rows], log=_log)
    print(markdown(result, runs.TRAINING))
    return 0


def _export(args) -> int:
    out = writable_file(Path(args.onnx))  # before any work: export writes it whole, or nothing
    remove_stale_temps(out)
    done = export(args.policy, out)
    print(f"wrote {done['onnx']} ({done['bytes']:,} bytes): the deterministic policy of {done['policy']} "
          f"(sha256 {done['policy_sha256'][:12]}); inputs, outputs and units in its metadata and docs/interop.md")
    return 0


def _pages(args) -> int:
    root = Path(args.root)
    for page in sorted({page for page, _ in pages.BLOCKS}):
        path = root / page
        try:
            text = pages.render(page, path.read_text(), root)
        except (OSError, ValueError, KeyError) as e:
            raise UsageError(f"cannot make {path}'s blocks: {e}") from None
        atomic_write_bytes(path, text.encode())
        print(f"wrote {path}: " + ", ".join(name for where, name in pages.BLOCKS if where == page))
    return 0


COMMANDS = {"pages": _pages, "ship": _ship, "table": _table, "seeds": _seeds, "runs": _runs, "export": _export}


def run(args) -> int:
    return COMMANDS[args.command](args)


def main(argv: list[str] | None = None) -> int:
    return cli.main(run, build_parser(), argv)


if __name__ == "__main__":
    from xuav_jax.machine import pin_cpu_numerics

    pin_cpu_numerics()  # before the first jax computation, as make train (xuav_jax.machine)
    sys.exit(main())
