"""A training run's folder, ``runs/<name>/``: the only place a run writes, and what ``--resume`` reads.

* ``checkpoint.msgpack``: everything the run is (atomic, periodic, on SIGINT/SIGTERM and
  final): every seed's ``TrainingState``, env states, replay buffer and cursor, and the
  evaluations and best policies so far, so a resumed run continues bit for bit;
* ``config.json``: the run's config tree; ``progress.csv`` and TensorBoard events: one row /
  point per seed per jitted call, cut back together to the checkpoint on resume, so neither
  holds progress that was lost;
* per seed (the folder itself for one seed, ``seed-<s>/`` for several): ``evals.json``,
  ``best_policy.*`` (the evaluations during training and the best policy so far),
  ``policy.msgpack`` + ``policy.json`` (the policy that ships), ``success_vs_time.png`` and
  ``result.json`` (the run's record: the first command and every resume's).

* ``checkpoint.previous.msgpack``: the checkpoint before the last (a hard link), which a resume
  that finds the last one damaged offers;
* ``.lock``: the lock (``fcntl.flock``) the one process writing the folder holds, with its
  process id; the kernel drops it when that process ends, however it ends.

The folder's lifecycle (its name, claim, lock, resume rule and discard) is
:class:`xuav_jax.sac.run.Run`'s; :class:`RunFolder` is the part of it that writes the files,
made by :meth:`~xuav_jax.sac.run.Run.train` alone.  Only the lead process (0) writes.  Temp
files of writes a kill interrupted are removed on start.  The TensorBoard file is opened with
the first point, so no run leaves an empty one.

Nothing is written through a symbolic link: a run folder holding one is refused
(:func:`check_no_links`), every file is written by ``files.atomic_write_bytes`` confined to the
folder, and the lock and the logs a run appends to are opened with ``O_NOFOLLOW`` and checked
to be regular files.  A resume keeps what it cannot read: a ``progress.csv`` row or an events
record that is damaged (not a write a kill cut short at the end) leaves the file, as it was, in
``<name>.damaged-<n>`` and one line to ``notify``, and the log goes on with every whole row.
"""

from __future__ import annotations

import csv
import fnmatch
import io
import json
import math
import os
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from xuav_jax import tree
from xuav_jax.errors import UserError
from xuav_jax.files import atomic_write_bytes, open_regular, read_regular, save_figure
from xuav_jax.sac import checkpoint as ckpt
from xuav_jax.sac.checkpoint import CHECKPOINT
from xuav_jax.sac.run_logs import CSV_FIELDS, EventsFile, keep_aside, read_progress, truncate_events

__all__ = ["CSV_FIELDS", "RunError", "RunFolder", "check_no_links", "plot_curve", "traces", "truncate_events"]

RUN_FILES = (CHECKPOINT, ckpt.previous_checkpoint(CHECKPOINT).name, "config.json", "progress.csv*", "events.out.tf*",
             "evals.json", "result.json", "policy.*", "best_policy.*", "success_vs_time.png", "evaluated", "seed-*")
"""the names (``fnmatch`` patterns) a run writes in its folder: any of them is a trace of a run"""


def _ratio(num: float, den: float) -> float:
    return num / den if den > 0 else float("nan")


class RunError(UserError):
    """A run folder that cannot be used as asked (in use, taken, damaged): one line."""


def traces(folder) -> list[str]:
    """The names in ``folder`` that a run writes (:data:`RUN_FILES`), sorted: what a fresh run
    there would overwrite or mix with its own.  Empty when the folder does not exist."""
    try:
        with os.scandir(folder) as it:
            names = [e.name for e in it]
    except (FileNotFoundError, NotADirectoryError):
        return []
    return sorted(n for n in names if any(fnmatch.fnmatchcase(n, p) for p in RUN_FILES))


def check_no_links(folder) -> None:
    """:class:`RunError` naming the first symbolic link in the run folder ``folder`` (at any depth,
    none followed): a run writes only its own regular files, never through a link to another."""
    for root, dirs, names in os.walk(folder):
        for name in sorted(dirs + names):
            if os.path.islink(os.path.join(root, name)):
                raise RunError(f"{os.path.join(root, name)} is a symbolic link: a run writes only its own files inside its "
                               "folder, never through a link; remove the link (or choose another --name)")


class RunFolder:
    """The files of one run, written in the folder :class:`xuav_jax.sac.run.Run` has claimed and
    locked (it checks the resume before this reads it); ``lead=False`` makes every write a no-op
    (other processes)."""

    def __init__(self, run_dir, lead: bool, config, env_name: str, obs_size: int, action_size: int,
                 seeds: list[int] | None = None, notify: Callable[[str], None] | None = None):
        self.dir = Path(run_dir)
        self.notify = notify
        """hears, in one line each, what a resume kept aside (damaged logs); None: ``warnings.warn``"""
        self.seeds = [config.train.seed] if seeds is None else list(seeds)
        self.lead = lead
        self.config = config
        self.env_name = env_name
        self.sizes = (int(obs_size), int(action_size))
        self.rows: list[dict] = []
        self.commands: list[str] = []
        self._csv = self._tb = None
        self._purge_step = None
        self.checkpoint_bytes = 0

    @property
    def checkpoint(self) -> Path:
        return self.dir / CHECKPOINT

    def seed_dir(self, index: int) -> Path:
        """Where seed ``index``'s policies and record go: the folder itself for one seed, else ``seed-<s>/``."""
        return self.dir if len(self.seeds) == 1 else self.dir / f"seed-{self.seeds[index]}"

    def start(self, carry, selector, resume: bool, command: str):
        """``(carry, wall_clock_s)``: on ``resume`` the checkpoint's ``(ts, env_state, buffer)`` and
        the selector's state, else ``carry`` saved as the first checkpoint.  Opens the CSV and
        TensorBoard logs, cut back to the checkpoint's step."""
        if os.path.isdir(self.dir):
            check_no_links(self.dir)
        if resume:  # every process reads the checkpoint (a shared folder)
            ts, meta = ckpt.load_checkpoint(self.checkpoint, carry[0], *self.sizes)
            templates = {"env_state": carry[1], "buffer": carry[2]}
            if meta.get("best"):
                templates["best"] = selector.stacked_template(ts)
            trees = ckpt.load_trees(self.checkpoint, templates) if meta.get("exact", False) else {}
            carry = (ts, trees.get("env_state", carry[1]), trees.get("buffer", carry[2]))
            selector.restore(meta["selection"], trees.get("best"))
            wall = float(meta.get("wall_clock_s", 0.0))
            self.commands = list(meta.get("commands", []))
            steps = int(meta["env_steps"])
            rows, damaged = self._read_csv()
            self.rows = [r for r in rows if int(r["env_steps"]) <= steps]
            ckpt.forget_read()
            if (damaged is None or damaged) and self.lead:
                self._tell(self._keep_csv_aside(damaged, len(self.rows)))
        else:
            wall = 0.0
        self.commands.append(command)
        if not self.lead:
            return carry, wall
        for i in range(len(self.seeds)):
            self.seed_dir(i).mkdir(exist_ok=True)
        for stale in self.dir.glob("**/.*.tmp"):  # writes a kill interrupted
            stale.unlink(missing_ok=True)
        if not resume:
            self.save(carry, selector, wall)
        self._write_csv()
        atomic_write_bytes(self.dir / "config.json",
                           (json.dumps({"env_name": self.env_name, **tree.to_dict(self.config)}, indent=2) + "\n").encode(),
                           within=self.dir)
        # purge_step drops the events an abandoned run wrote after the checkpoint
        steps = int(np.asarray(carry[0].env_steps).reshape(-1)[0])
        self._purge_step = steps + 1 if resume else None
        if resume:  # and the files themselves lose them, for readers other than TensorBoard
            for events in sorted(self.dir.glob("events.out.tfevents.*")):
                _, aside = truncate_events(events, steps + 1, within=self.dir)
                if aside is not None:
                    left = "its whole records before the damage stay" if events.exists() else "no record of it was whole"
                    self._tell(f"{events} is damaged (a record that does not match its CRC): the file as it was is kept "
                               f"as {aside.name}; {left}")
        path = self.dir / "progress.csv"
        self._csv = os.fdopen(open_regular(path, os.O_WRONLY | os.O_APPEND), "a", newline="")
        return carry, wall

    def _tell(self, line: str) -> None:
        if self.notify is not None:
            self.notify(line)
        else:
            warnings.warn(line, stacklevel=3)

    def _keep_csv_aside(self, damaged: list[int] | None, kept: int) -> str:
        """Put the damaged ``progress.csv`` aside as it was (``damaged``: its damaged line numbers,
        None for a header not this version's); the line that says so."""
        path = self.dir / "progress.csv"
        aside = keep_aside(path, read_regular(path), self.dir)
        if damaged is None:
            return (f"{path}'s header is not this version's (damaged, or another version's log): the file is kept as "
                    f"{aside.name} and the log starts again at the checkpoint")
        lines = ", ".join(map(str, damaged[:5])) + (" ..." if len(damaged) > 5 else "")
        return (f"{path} has {len(damaged)} damaged row{'s' if len(damaged) > 1 else ''} (line {lines}): the file as it was "
                f"is kept as {aside.name}; the log goes on with its {kept} whole rows up to the checkpoint")

    def save(self, carry, selector, wall_clock: float) -> None:
        """Write the checkpoint (atomic) of ``carry = (ts, env_state, buffer)`` and the selector,
        after flushing the logs: a kill then loses no logged point the checkpoint covers.  With
        several processes the env states and replay (split over hosts) are not saved: a resume
        then refills the replay (``exact: false`` in the checkpoint)."""
        import jax

        exact = jax.process_count() == 1
        trees = {"env_state": carry[1], "buffer": carry[2]} if exact else {}
        if selector.best is not None:
            trees["best"] = selector.best
        if self.lead:
            if self._tb is not None:
                self._tb.flush()
            self.checkpoint_bytes = ckpt.save_checkpoint(
                self.checkpoint, carry[0], self.config, *self.sizes,
                {"env": self.env_name, "wall_clock_s": wall_clock, "commands": self.commands, "seeds": self.seeds,
                 "exact": exact, "best": selector.best is not None, "selection": selector.state()}, trees)

    def log(self, ts, summary: dict, wall_clock: float, seconds: float, steps_per_call: int) -> list[dict]:
        """Append one CSV row and TensorBoard point per seed for a call's ``summary`` (seed axis
        first); return the rows."""
        rows = []
        for i, seed in enumerate(self.seeds):
            pick = lambda x: np.asarray(x).reshape(len(self.seeds), -1)[i, 0]  # noqa: E731
            one = {k: pick(v) for k, v in summary.items()}
            rows.append(self._log_one(seed, {k: pick(getattr(ts, k)) for k in ("iteration", "env_steps", "updates")}, one,
                                      wall_clock, seconds, steps_per_call, "" if len(self.seeds) == 1 else f"seed_{seed}/"))
        return rows

    def _log_one(self, seed: int, counters: dict, summary: dict, wall_clock: float, seconds: float, steps_per_call: int,
                 prefix: str) -> dict:
        episodes = float(summary["episodes"])
        row = {
            "seed": seed, "iteration": int(counters["iteration"]), "env_steps": int(counters["env_steps"]),
            "updates": int(counters["updates"]),
            "wall_clock_s": round(wall_clock, 3), "steps_per_s": round(steps_per_call / max(seconds, 1e-9), 1),
            "episodes": int(episodes), "success_rate": _ratio(float(summary["success"]), episodes),
            "crash_rate": _ratio(float(summary["crash"]), episodes),
            "out_of_bounds_rate": _ratio(float(summary["out_of_bounds"]), episodes),
            "time_limit_rate": _ratio(float(summary["time_limit"]), episodes),
            "mean_return": _ratio(float(summary["return_sum"]), episodes),
            "mean_length": _ratio(float(summary["length_sum"]), episodes),
            **{k: float(summary[k]) for k in ("alpha", "critic_loss", "actor_loss", "alpha_loss", "entropy", "q_mean")},
            "replay_size": int(summary["replay_size"]),
        }
        if not self.lead:
            return row
        csv.DictWriter(self._csv, fieldnames=CSV_FIELDS).writerow(row)
        self._csv.flush()
        self.rows.append({k: str(v) for k, v in row.items()})
        if self._tb is None:  # opened with its first point: no empty events file
            self._tb = EventsFile(self.dir, purge_step=self._purge_step)
        for k, v in row.items():
            if k not in ("seed", "iteration", "env_steps") and not (isinstance(v, float) and math.isnan(v)):
                self._tb.add_scalar(prefix + k, v, row["env_steps"])
        return row

    def write_json(self, name: str, payload, seed_index: int | None = None) -> None:
        """``name`` in the folder, or in seed ``seed_index``'s folder."""
        if self.lead:
            folder = self.dir if seed_index is None else self.seed_dir(seed_index)
            atomic_write_bytes(folder / name, (json.dumps(payload, indent=1) + "\n").encode(), within=self.dir)

    def close(self) -> None:
        for f in (self._csv, self._tb):
            if f is not None:
                f.close()
        self._csv = self._tb = None

    def curve(self, seed: int | None = None) -> dict:
        """Success rate of the episodes (of ``seed``, default the first) finished in each call vs env steps and seconds."""
        seed = self.seeds[0] if seed is None else seed
        keep = [r for r in self.rows if r.get("success_rate") not in ("", None, "nan") and int(r.get("seed") or seed) == seed]
        return {"env_steps": [int(r["env_steps"]) for r in keep],
                "wall_clock_s": [round(float(r["wall_clock_s"]), 3) for r in keep],
                "success_rate": [float(r["success_rate"]) for r in keep]}

    def _read_csv(self) -> tuple[list[dict], list[int] | None]:
        """``(rows, damaged)`` of the folder's ``progress.csv`` (:func:`~xuav_jax.sac.run_logs.read_progress`)."""
        return read_progress(self.dir / "progress.csv")

    def _write_csv(self) -> None:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_bytes(self.dir / "progress.csv", buf.getvalue().encode(), within=self.dir)


def plot_curve(curve: dict, path: Path, title: str, evals: list[dict] | None = None, within=None) -> None:
    """Success rate per log point (and its running mean) against wall clock, with the evaluations
    (``within``: the folder below which no name may be a link, ``files.atomic_write_bytes``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    seconds, rates = curve["wall_clock_s"], curve["success_rate"]
    scale, unit = (60.0, "min") if seconds and seconds[-1] > 120 else (1.0, "s")
    t = [x / scale for x in seconds]
    k = max(1, len(rates) // 25)
    if k > 1:  # a running mean so the trend reads through the per-call noise
        ax.plot(t, rates, lw=0.8, alpha=0.4, label="training episodes per log point")
        smooth = [sum(rates[max(0, i - k + 1): i + 1]) / len(rates[max(0, i - k + 1): i + 1]) for i in range(len(rates))]
        ax.plot(t, smooth, lw=2, label=f"running mean of {k}")
    else:
        ax.plot(t, rates, lw=1.5, marker=".", label="training episodes per log point")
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
    save_figure(fig, path, within=within, dpi=120)
    plt.close(fig)
