"""What every command line shares: one-line errors (exit 2), argument types, config overrides.

A bad argument, value or input file a user can fix ends in ``error: <one line>`` on stderr and
exit status 2, never a usage block or a traceback: :class:`OneLineParser` for argparse's own
errors, :func:`main` for the errors the program raises (every :class:`xuav_jax.errors.UserError`,
and a path the file system refuses as too long, ``ENAMETOOLONG``, wherever it is first looked at).
SIGINT and SIGTERM end every command in one line, exit 130 / 143 (:mod:`xuav_jax.signals`).
"""

from __future__ import annotations

import argparse
import errno
import math
import os
import sys
import typing
from typing import Callable, NamedTuple, Sequence

from xuav_jax import tree
from xuav_jax.errors import UsageError, UserError
from xuav_jax.files import portable_command
from xuav_jax.signals import Stopper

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


def seed_list(text: str) -> list[int]:
    """argparse type of every list of seeds (``--seeds 0-7`` or ``0,3,5``): distinct seeds in ``[0, 2**32)``."""
    try:
        if "-" in text.strip("-") and "," not in text:
            lo, hi = (int(x) for x in text.split("-"))
            values = list(range(lo, hi + 1)) if 0 <= lo <= hi <= MAX_SEED and hi - lo < 4096 else []
        else:
            values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        values = []
    if not values or min(values) < 0 or max(values) > MAX_SEED or len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"--seeds must be distinct integers in [0, 2**32), e.g. 0-7 or 0,3,5; got {text!r}")
    return values


def width_height(option: str, lo: int, hi: int, even: bool = False):
    """argparse type of an image size ``WIDTHxHEIGHT`` (``1280x720``): each in ``[lo, hi]``, even
    numbers where ``even``; ``option`` names the flag in the error."""
    def parse(text: str) -> tuple[int, int]:
        try:
            w, h = (int(v) for v in text.lower().split("x"))
        except ValueError:
            w = h = 0
        if not (lo <= w <= hi and lo <= h <= hi) or (even and (w % 2 or h % 2)):
            bounds = f"even numbers {lo}..{hi}" if even else f"{lo}..{hi} pixels each"
            raise argparse.ArgumentTypeError(f"{option} must be WIDTHxHEIGHT, {bounds}, got {text!r}")
        return w, h
    return parse


def seed_type(what: str = "a seed"):
    """argparse type of every seed on every command (goal, layout, training): ``0 <= seed < 2**32``."""
    return integer(0, MAX_SEED, what)


seed = seed_type()
episodes = integer(1, MAX_EPISODES, "--episodes")
"""argparse type of every episode count on every command: ``1 .. MAX_EPISODES``"""
MAX_WINDOW = 10_000
"""the longest explanation window (1,000 s at 10 Hz; the deploy pilot keeps one in memory)"""
window_size = integer(2, MAX_WINDOW, "--window-size")
"""argparse type of every explanation window size (explain, report, deploy): ``2 .. MAX_WINDOW`` steps
(the action classes compare steps within the window)"""
positive = integer(1, None, "the value")
non_negative = integer(0, None, "the value")


def add_attribution_arguments(parser: argparse.ArgumentParser, attribution, method_default: str | None = "default",
                              method_note: str = "", reference_note: str = "") -> None:
    """``--method`` (an attribution method of ``attribution.METHODS``) and ``--reference`` (what
    its contributions are measured against), the same on every command that explains (explain,
    report, deploy).  ``attribution``: the module :mod:`xuav_jax.explain.attribution`, passed
    by the command (this floor imports no room above it).  ``method_default``: ``"default"`` for
    the package's default method, or what the command passes on (None: it picks by mode,
    ``method_note`` says how)."""
    default = attribution.DEFAULT_METHOD if method_default == "default" else method_default
    note = method_note or "; gradient is the paper's"
    parser.add_argument("--method", default=default, choices=tuple(attribution.METHODS),
                        help=f"attribution method (default {attribution.DEFAULT_METHOD}{note})")
    parser.add_argument("--reference", default=attribution.DEFAULT_REFERENCE,
                        help=f"what contributions are measured against: {' or '.join(attribution.REFERENCES)} (of the "
                             f"recording), or one comma-separated value per feature, 29 for the 5x5 grid (default "
                             f"{attribution.DEFAULT_REFERENCE}{reference_note})")


class ConfigScope(NamedTuple):
    """What a command's config flags may set: leaves under ``prefixes`` (every leaf when empty),
    except the paths of ``own``, which the command sets from its own options (path -> option)."""

    prefixes: tuple[str, ...]
    own: dict[str, str]


class _Assign(argparse.Action):
    """A config flag: appends ``PATH=VALUE`` to ``--set``'s list, in command-line order (a bool
    flag's ``--no-`` form appends ``PATH=false``), after checking the value parses."""

    def __init__(self, option_strings, dest, leaf: tree.Leaf, **kwargs):
        self.leaf = leaf
        if leaf.type is bool:
            option_strings = [o for s in option_strings for o in (s, "--no-" + s[2:])]
            kwargs["nargs"] = 0
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        if self.leaf.type is bool:
            text = "false" if option_string.startswith("--no-") else "true"
        else:
            text = values if isinstance(values, str) else ",".join(values)
        try:
            tree.parse_value(self.leaf.type, text, self.leaf.path)
        except tree.ConfigError as e:
            raise argparse.ArgumentError(self, str(e)) from None
        setattr(namespace, self.dest, [*(getattr(namespace, self.dest, None) or []), f"{self.leaf.path}={text}"])


def add_config_arguments(parser: argparse.ArgumentParser, root, prefixes: tuple[str, ...] = ("env.",),
                         own: dict[str, str] | None = None, presets: dict | None = None) -> None:
    """``--set PATH=VALUE ...`` and one flag per leaf of the config tree ``root`` under ``prefixes``
    (every leaf when empty): ``--env.reward.alpha1 40``, and ``--alpha1 40`` too where the last
    name is unique in ``root`` and is not (a prefix of) one of the command's own options (explain's
    ``--method`` stays the attribution method, trust's ``--methods`` keeps its abbreviation).  Each leaf is listed
    once in ``--help``, with its docstring and its value in ``presets`` (``{name: config}``,
    default: ``root``'s).  ``own``: paths the command sets from its own options (``{"env.scene":
    "--scene"}``), which get no flag and which ``--set`` may not touch.  Every flag lands in
    ``args.overrides`` as ``PATH=VALUE``, in order; :func:`configured` applies them."""
    own = dict(own or {})
    parser.set_defaults(config_scope=ConfigScope(tuple(prefixes), own))
    if parser.usage is None:  # the options so far, then the config flags in one item, not ~60
        parser.usage = " ".join(parser.format_usage().split()[1:]).replace("%", "%%") + " [--set PATH=VALUE ...] [--PATH V ...]"
    example = " ".join(f"{p}{'reward.alpha1=50' if p == 'env.' else 'num_envs=64'}" for p in (prefixes or ("env.", "train.")))
    parser.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[], metavar="PATH=VALUE",
                        help=f"override config fields by path, e.g. --set {example}; each field also has a flag (below)")
    short = tree.short_names(root)
    theirs = list(parser._option_string_actions)  # the command's own options
    presets = presets or {"": root}
    groups = {}
    for leaf in tree.leaves(root):
        if (prefixes and not leaf.path.startswith(prefixes)) or leaf.path in own:
            continue
        names = ["--" + leaf.path]
        alias = "--" + short[leaf.path].replace("_", "-") if leaf.path in short else None
        if alias and not any(o.startswith(a) for o in theirs for a in (alias, "--no-" + alias[2:])):
            names.append(alias)  # not where the command has that option, or one it abbreviates (--method: --methods)
        section = leaf.path.rsplit(".", 1)[0]
        group = groups.get(section) or groups.setdefault(section, parser.add_argument_group(f"config: {section}"))
        values = {name: tree.get(config, leaf.path) for name, config in presets.items()}
        shown = (f"{next(iter(values.values()))}" if len(set(map(repr, values.values()))) == 1
                 else ", ".join(f"{name} {v}" for name, v in values.items()))
        kwargs = {}
        if typing.get_origin(leaf.type) is tuple:
            kwargs = {"nargs": "*", "metavar": "N"}
        elif leaf.type is not bool:
            kwargs = {"metavar": "V"}
        group.add_argument(*names, dest="overrides", action=_Assign, leaf=leaf, default=[],
                           help=f"{leaf.doc} [{shown}]".replace("%", "%%"), **kwargs)


def configured(args, base):
    """``base`` (a config root) with the command line's ``--set`` assignments and config flags
    applied in order, validated; ``UsageError`` for a bad path, value or a path the command sets
    from its own option."""
    scope = getattr(args, "config_scope", ConfigScope((), {}))
    try:
        for assignment in args.overrides:
            path = assignment.partition("=")[0].strip()
            if path in scope.own:
                raise UsageError(f"{path} is set by {scope.own[path]} here, not --set")
        config = tree.apply(base, args.overrides, allowed=scope.prefixes)
        tree.validate(config)
    except tree.ConfigError as e:
        raise UsageError(str(e)) from None
    return config


def command(module: str, args) -> str:
    """The command that ran, as a result records it: ``python -m <module> ...`` with the parsed
    ``args``' arguments, every absolute path in its portable form (:func:`xuav_jax.files.portable_command`)."""
    return portable_command(module, getattr(args, "command_line", sys.argv[1:]))


def main(run: Callable[[argparse.Namespace], int], parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and call ``run(args)``; every user error becomes one line and exit 2.
    ``args.command_line`` holds the arguments as given (for :func:`command`)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help (0) or OneLineParser.error (2), already printed
        return int(e.code or 0)
    args.command_line = argv
    try:
        with Stopper():  # SIGINT/SIGTERM/SIGHUP/SIGQUIT: one line, exit 128 + signal, at once (xuav_jax.signals)
            check_backend()
            return run(args)
    except UserError as e:
        print(f"error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except OSError as e:  # a path a user gave that no file system takes, wherever it is first looked at
        if e.errno != errno.ENAMETOOLONG:
            raise
        print(f"error: {_too_long(os.fsdecode(e.filename or ''))}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # JAX's refusal of a backend it cannot start (JAX_PLATFORMS, a lost device)
        if "Unable to initialize backend" not in str(e):
            raise
        print(f"error: {_backend_line(str(e))}", file=sys.stderr)
        return 2


def _too_long(name: str) -> str:
    """The one line of a path the file system refuses as too long (``ENAMETOOLONG``)."""
    shown = name if len(name) <= 80 else f"{name[:60]}...{name[-16:]}"
    size, path_max = len(os.fsencode(name)), os.pathconf("/", "PC_PATH_MAX")
    why = (f"{size} bytes, longer than the {path_max} (PATH_MAX) a path may have" if size >= path_max
           else "a name in it is longer than the file system allows")
    return f"the path {shown or '(unnamed)'} cannot be used: {why}; give a shorter one"


def _backend_line(message: str) -> str:
    first = " ".join(message.split("(set JAX_PLATFORMS")[0].split())
    return (f"JAX cannot start the backend {os.environ.get('JAX_PLATFORMS') or ''!r}: {first[:300]}; "
            "unset JAX_PLATFORMS or name an installed backend (cpu)")


def check_backend() -> None:
    """``UsageError`` when ``JAX_PLATFORMS`` names a backend JAX cannot start here.  Skipped for a
    run of several processes (JAX must not start a backend before ``jax.distributed.initialize``)."""
    if not os.environ.get("JAX_PLATFORMS") or os.environ.get("JAX_COORDINATOR_ADDRESS") or "--coordinator-address" in " ".join(sys.argv):
        return
    import jax

    try:
        jax.devices()
    except RuntimeError as e:
        raise UsageError(_backend_line(str(e))) from None
    except AssertionError:  # JAX's own assertion when no backend of the list could start (a 'cuda' without its plugin)
        raise UsageError(_backend_line("no backend of the list could start")) from None
