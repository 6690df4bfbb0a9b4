"""``python -m xuav_jax.eval --scene urban``: the paper's Table I for a policy on a scene.

Runs ``--episodes`` episodes in parallel, each with a random goal 120 m away, with the
deterministic policy (the mean action); the same ``--seed`` gives the same goals, flights and
table.  Prints the table in the paper's form and writes, under ``runs/eval/<scene>/`` (or
``--out``): ``table.json``, ``topview.png`` (Fig. 4) and ``episodes.npz`` (the recording
``python -m xuav_jax.explain`` and ``python -m xuav_jax.report`` read).  Any env setting can
be changed by its path: ``--env.reward.alpha1 40`` (``--alpha1 40``) or ``--set env.reward.alpha1=40``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from xuav_jax import cli
from xuav_jax.errors import UsageError
from xuav_jax.files import remove_stale_temps, writable_folder
from xuav_jax.scenes.layout import SCENE_KINDS

MAX_EPISODES = cli.MAX_EPISODES
OWN = {"env.scene": "--scene", "env.scene_seed": "--scene-seed"}
"""the env fields this command's own options set"""


def build_parser():
    from xuav_jax.config import Config

    p = cli.OneLineParser(prog="python -m xuav_jax.eval", description=__doc__.split("\n\n")[0].strip("`"))
    p.add_argument("--scene", default="suburban", choices=SCENE_KINDS, help="scene to evaluate on")
    p.add_argument("--episodes", type=cli.episodes, default=100,
                   help=f"episodes, flown in parallel in batches of 4096 (at most {MAX_EPISODES}: the recording "
                        "keeps every step, about 70 kB an episode)")
    p.add_argument("--seed", type=cli.seed, default=0, help="goal/heading seed: same seed, same table")
    p.add_argument("--scene-seed", type=cli.seed_type("--scene-seed"), default=None,
                   help="evaluate on the layout `python -m xuav_jax.scenes --seed N` makes (default: the committed scene)")
    p.add_argument("--checkpoint", default=None, help="policy .msgpack (default: the shipped policy)")
    p.add_argument("--policy", default="sac", choices=("sac", "straight"), help="the SAC policy or the fly-straight baseline")
    p.add_argument("--out", default=None, help="output folder (default runs/eval/<scene>)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--devices", type=cli.positive, default=None, metavar="N",
                   help="split the episodes over N local devices (default: all; same results on any N)")
    cli.add_config_arguments(p, Config(), own=OWN)
    return p


def run(args) -> int:
    from xuav_jax.flight.table import evaluate, format_table
    from xuav_jax.parallel import device_mesh

    device_mesh(args.devices, local=True)  # DeviceError (exit 2) before any work
    from xuav_jax.config import Config
    from xuav_jax.sim.env import EnvConfig

    config = cli.configured(args, Config(env=EnvConfig(scene=args.scene, scene_seed=args.scene_seed))).env
    out = Path(args.out) if args.out else Path("runs") / "eval" / (
        args.scene if args.scene_seed is None else f"{args.scene}_seed{args.scene_seed}")
    if args.checkpoint and not Path(args.checkpoint).is_file():
        raise UsageError(f"checkpoint {args.checkpoint} does not exist")
    writable_folder(out)  # before any compilation; evaluate makes the folder when it writes
    remove_stale_temps(*(out / f"{stem}{tag}.{ext}" for stem, ext in (("episodes", "npz"), ("table", "json"), ("topview", "png"))
                             for tag in ("", "_straight")))
    row = evaluate(config, args.episodes, args.seed, args.policy, args.checkpoint, out, quiet=args.quiet,
                   devices=args.devices)
    print(format_table([row]))
    print(f"({row['seconds']:.1f} s incl. compilation; wrote {out}/)")
    return 0


def main(argv: list[str] | None = None) -> int:
    return cli.main(run, build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
