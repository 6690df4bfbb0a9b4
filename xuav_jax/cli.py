"""What every command line shares: one-line errors (exit 2), argument types, ``--set`` overrides.

A bad argument, value or input file a user can fix ends in ``error: <one line>`` on stderr and
exit status 2, never a usage block or a traceback: :class:`OneLineParser` for argparse's own
errors, :func:`main` for the errors the program raises (every :class:`xuav_jax.errors.UserError`).
"""

from __future__ import annotations

import argparse
import glob
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Callable, Sequence

from xuav_jax.errors import UsageError, UserError  # noqa: F401  (UsageError: the commands raise it from here)

MAX_SEED = 2**32 - 1  # jax.random.PRNGKey takes a uint32 seed
MAX_EPISODES = 20_000
"""the most episodes one command flies or re-flies (eval, explain, report, release table): the
recording keeps every step, about 70 kB an episode, so 20,000 is about 1.4 GB"""


class OneLineParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are ``error: <message> (see --help)``, exit 2."""

    def error(self, message):
        print(f"error: {message} (see --help)", file=sys.stderr)
        sys.exit(2)


def integer(lo: int | None = None, hi: int | None = None, what: str = "value"):
    """argparse type: an integer in ``[lo, hi]``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or (lo is not None and v < lo) or (hi is not None and v > hi):
            bounds = f" >= {lo}" if hi is None else f" in [{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"{what} must be an integer{bounds if lo is not None else ''}, got {text!r}")
        return v
    return parse


def number(lo: float | None = None, what: str = "value", inclusive: bool = True):
    """argparse type: a finite float ``>= lo`` (``> lo`` unless ``inclusive``)."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        ok = math.isfinite(v) and (lo is None or (v >= lo if inclusive else v > lo))
        if not ok:
            bound = "" if lo is None else f" {'>=' if inclusive else '>'} {lo}"
            raise argparse.ArgumentTypeError(f"{what} must be a finite number{bound}, got {text!r}")
        return v
    return parse


def int_list(text: str) -> list[int]:
    """argparse type: comma-separated non-negative integers."""
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        values = []
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError(f"expected comma-separated non-negative integers, got {text!r}")
    return values


def seed_type(what: str = "a seed"):
    """argparse type of every seed on every command (goal, layout, training): ``0 <= seed < 2**32``."""
    return integer(0, MAX_SEED, what)


seed = seed_type()
episodes = integer(1, MAX_EPISODES, "--episodes")
"""argparse type of every episode count on every command: ``1 .. MAX_EPISODES``"""
positive = integer(1, None, "the value")
non_negative = integer(0, None, "the value")


def _nearest_existing(path: Path) -> Path:
    p = Path(os.path.abspath(path))
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def writable_folder(path, what: str | None = None) -> Path:
    """``path`` if it is, or can be made, a folder this process can write files in; else a
    ``UsageError`` naming it.  Creates nothing (a probe file in the nearest existing folder is
    removed at once): call it before the work, make the folder when the first file is written."""
    path = Path(path)
    name = what or str(path)
    base = _nearest_existing(path)
    if not base.is_dir():
        raise UsageError(f"cannot write to {name}: {base} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".xuav-write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise UsageError(f"cannot write to {name}: {base} is not writable ({e.strerror or e})") from None
    return path


def writable_file(path, what: str | None = None) -> Path:
    """``path`` if a file can be written there (its folder by :func:`writable_folder`); creates nothing."""
    path = Path(path)
    name = what or str(path)
    if path.is_dir():
        raise UsageError(f"cannot write {name}: it is a folder")
    try:
        writable_folder(path.parent, name)
    except UsageError as e:
        raise UsageError(str(e).replace("cannot write to ", "cannot write ", 1)) from None
    if path.exists() and not os.access(path, os.W_OK):
        raise UsageError(f"cannot write {name}: it is read-only")
    return path


def remove_stale_temps(*outputs) -> None:
    """Remove the temporary files a killed atomic write of ``outputs`` left (``.<name>.*.tmp*``)."""
    for out in outputs:
        out = Path(out)
        if out.parent.is_dir():
            for stale in out.parent.glob(f".{glob.escape(out.name)}.*.tmp*"):
                try:
                    stale.unlink()
                except OSError:
                    pass


def add_set_argument(parser: argparse.ArgumentParser, scope: str = "env") -> None:
    """``--set PATH=VALUE ...``: override leaves of the config tree under ``scope``."""
    parser.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[], metavar="PATH=VALUE",
                        help=f"override config fields, e.g. --set {scope}.reward.alpha1=50 {scope}.camera.fov_h_deg=100 "
                             "(every field: python -m xuav_jax.train --help)")


def env_config(args, **fields):
    """The :class:`xuav_jax.sim.env.EnvConfig` of a command's ``--set env.*`` overrides plus ``fields``
    (e.g. ``scene=args.scene``); ``UsageError`` for a bad override or value."""
    import dataclasses

    from xuav_jax import config as cfg
    from xuav_jax import tree

    try:
        root = cfg.Config(env=dataclasses.replace(cfg.Config().env, **fields))
        root = tree.apply(root, getattr(args, "overrides", []), allowed=("env.",))
        tree.validate(root)
    except tree.ConfigError as e:
        raise UsageError(str(e)) from None
    return root.env


def main(run: Callable[[argparse.Namespace], int], parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and call ``run(args)``; every user error becomes one line and exit 2."""
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help (0) or OneLineParser.error (2), already printed
        return int(e.code or 0)
    try:
        return run(args)
    except UserError as e:
        print(f"error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
