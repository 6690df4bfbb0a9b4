"""``python -m xuav_jax.scenes --kind suburban|urban --seed N --out PATH``: write a scene's MJCF.

``python -m xuav_jax.scenes --check PATH`` loads an MJCF scene the way the environment does
and reports its obstacles and usable goal bearings (exit 2 if it cannot be used).
"""

from __future__ import annotations

import argparse
import os
import sys

from xuav_jax._cli import OneLineParser
from xuav_jax.scenes import SCENE_KINDS, generate, scene_xml


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"seed must be a non-negative integer, got {text!r}")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(
        prog="python -m xuav_jax.scenes",
        description="Generate a procedural scene as MJCF. The same kind and seed always give the same file.",
    )
    parser.add_argument("--kind", choices=SCENE_KINDS, help="scene kind (required unless --check)")
    parser.add_argument("--seed", type=_seed, default=0, help="layout seed (non-negative integer, default 0)")
    parser.add_argument("--out", help="output MJCF path (required unless --check)")
    parser.add_argument("--check", metavar="PATH", help="validate an MJCF scene file instead of generating one")
    args = parser.parse_args(argv)
    if args.check:
        return _check(args.check)
    if args.kind is None or args.out is None:
        parser.error("--kind and --out are required (or use --check PATH)")
    xml = scene_xml(args.kind, args.seed)
    out_dir = os.path.dirname(os.path.abspath(args.out))
    try:
        os.makedirs(out_dir, exist_ok=True)
        tmp = args.out + ".tmp"
        with open(tmp, "w") as f:
            f.write(xml)
        os.replace(tmp, args.out)
    except OSError as e:
        print(f"error: cannot write {args.out}: {e.strerror}", file=sys.stderr)
        return 2
    n = len(generate(args.kind, args.seed).primitives)
    print(f"wrote {args.out} ({args.kind}, seed {args.seed}, {n} obstacle geoms)")
    return 0


def _check(path: str) -> int:
    from xuav_jax.env import SceneError, make_env

    try:
        env = make_env(path=path)
    except SceneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    counts = {k: int(len(a["pos"])) for k, a in env._arrays.items()}
    print(f"{path}: obstacles {counts}, {env.goal_bearings.shape[0]} of {env.config.goal_table} goal bearings "
          f"clear, rays cast per type {dict(zip(counts, env.tables.k))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
