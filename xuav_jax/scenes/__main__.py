"""``python -m xuav_jax.scenes --kind suburban|urban --seed N --out PATH``: write a scene's MJCF.

``python -m xuav_jax.scenes --check PATH`` loads an MJCF scene the way the environment does
and reports its obstacles and usable goal bearings (exit 2 if it cannot be used), for the env
settings it reads: the camera, the goal distance and the goal table (``--set env.camera.fov_h_deg=100``,
``--env.goal_distance 100``).
"""

from __future__ import annotations

import sys

import numpy as np

from xuav_jax import cli
from xuav_jax._quiet import mujoco
from xuav_jax.config import Config
from xuav_jax.errors import UsageError
from xuav_jax.files import atomic_write_bytes, remove_stale_temps, writable_file
from xuav_jax.scenes import SCENE_KINDS, generate, scene_xml
from xuav_jax.scenes.layout import WORKSPACE_HALF
from xuav_jax.scenes.loading import SceneError, load_model
from xuav_jax.sim import depth, starts
from xuav_jax.sim.env import EnvConfig

CHECK_READS = ("env.camera.", "env.goal_distance", "env.goal_table")
"""the env settings --check reads, and so the ones it can be given"""


def build_parser() -> cli.OneLineParser:
    p = cli.OneLineParser(prog="python -m xuav_jax.scenes",
                          description="Generate a procedural scene as MJCF. The same kind and seed always give the same file.")
    p.add_argument("--kind", choices=SCENE_KINDS, help="scene kind (required unless --check)")
    p.add_argument("--seed", type=cli.seed, default=0, help="layout seed (0 <= seed < 2**32, as every command's; default 0)")
    p.add_argument("--out", help="output MJCF path (required unless --check)")
    p.add_argument("--check", metavar="PATH", help="validate an MJCF scene file instead of generating one")
    cli.add_config_arguments(p, Config(), prefixes=CHECK_READS)
    return p


def run(args) -> int:
    env = cli.configured(args, Config()).env
    if args.check:
        return check(args.check, env)
    if args.overrides:
        raise UsageError("env settings are read by --check only; a generated scene depends on --kind and --seed alone")
    if args.kind is None or args.out is None:
        raise UsageError("--kind and --out are required (or use --check PATH)")
    out = writable_file(args.out)  # before the work; made whole or not at all
    xml = scene_xml(args.kind, args.seed)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(out)
        atomic_write_bytes(out, xml.encode())
    except OSError as e:
        raise UsageError(f"cannot write {args.out}: {e.strerror}") from None
    n = len(generate(args.kind, args.seed).primitives)
    print(f"wrote {args.out} ({args.kind}, seed {args.seed}, {n} obstacle geoms)")
    return 0


def check(path: str, env=None) -> int:
    """Load ``path`` as the env of ``env`` (an ``EnvConfig``; default: the defaults) would; report
    obstacles, clear goal bearings and casting sizes."""
    env = env or EnvConfig()
    model = load_model(path=path)
    obstacles = depth.obstacle_arrays(model)
    counts = {k: int(len(a["pos"])) for k, a in obstacles.items()}
    if not sum(counts.values()):
        raise SceneError(f"{path} has no box, capsule or sphere obstacle in its world body")
    tables = depth.build_tables(model, env.camera, WORKSPACE_HALF)
    bearings = starts.goal_bearings(tables, np.zeros((1, 2)), env.goal_distance, env.goal_table)[0]
    print(f"{path}: obstacles {counts}, {len(bearings)} of {env.goal_table} goal bearings clear, "
          f"rays cast per type {dict(zip(counts, tables.k))}")
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "uav") < 0:
        print("note: the file has no 'uav' body; the env flies its own (xuav_jax.sim.dynamics), so none is needed")
    return 0


def main(argv: list[str] | None = None) -> int:
    return cli.main(run, build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
