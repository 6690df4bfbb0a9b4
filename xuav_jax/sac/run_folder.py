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
  process id (:class:`FolderLock`); the kernel drops it when that process ends, however it ends.

Only the lead process (0) writes.  Temp files of writes a kill interrupted are removed on start.
A run that fails or is stopped before its first training call ends leaves no folder it made
(:meth:`RunFolder.discard`, :class:`Claim`); the TensorBoard file is opened with the first point,
so no run leaves an empty one.  A ``progress.csv`` damaged after its last whole row (a cut write,
stray bytes) is cut back to that row on resume.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import math
import os
import shutil
from pathlib import Path

import numpy as np

from xuav_jax import tree
from xuav_jax.errors import UserError
from xuav_jax.files import atomic_write_bytes, save_figure
from xuav_jax.sac import checkpoint as ckpt
from xuav_jax.sac.checkpoint import CHECKPOINT

LOCK = ".lock"
"""the lock file's name in a run folder"""
CSV_FIELDS = (
    "seed", "iteration", "env_steps", "updates", "wall_clock_s", "steps_per_s", "episodes", "success_rate",
    "crash_rate", "out_of_bounds_rate", "time_limit_rate", "mean_return", "mean_length", "alpha",
    "critic_loss", "actor_loss", "alpha_loss", "entropy", "q_mean", "replay_size",
)  # fmt: skip


def _ratio(num: float, den: float) -> float:
    return num / den if den > 0 else float("nan")


class RunError(UserError):
    """A run folder that cannot be used as asked (in use, taken, damaged): one line."""


class Claim:
    """The outermost folder a run made for itself (the run folder, or a runs folder above it),
    removed again by :meth:`discard` while the run holds no progress (:meth:`keep`)."""

    def __init__(self, made: Path | None):
        self.made = made

    @classmethod
    def making(cls, folder: Path) -> "Claim":
        """Make ``folder`` (and its missing parents) and claim what was made."""
        missing = [p for p in (folder, *folder.parents) if not p.exists()]
        folder.mkdir(parents=True, exist_ok=True)
        return cls(missing[-1] if missing else None)

    def keep(self) -> None:
        self.made = None

    def discard(self) -> str:
        """Remove what was made; what was done, in words ("" when nothing)."""
        made, self.made = self.made, None
        if made is None:
            return ""
        shutil.rmtree(made, ignore_errors=True)
        return f"removed {made}, which it had made"


class FolderLock:
    """One writer per run folder: an exclusive ``fcntl.flock`` on ``<folder>/.lock``, which holds
    the holder's process id.  The kernel releases it when the holder ends (a crash, SIGKILL), so
    a dead holder never blocks; a live one makes :meth:`acquire` raise :class:`RunError` naming it."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.path = self.folder / LOCK
        self._fd = None

    def holder(self) -> int | None:
        """The process id holding the lock now, or None (no lock file, or nobody holds it).  Creates nothing."""
        try:
            fd = os.open(self.path, os.O_RDWR)
        except OSError:
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return self._pid(fd) or -1
        else:
            fcntl.flock(fd, fcntl.LOCK_UN)
            return None
        finally:
            os.close(fd)

    def refuse_if_held(self) -> None:
        """:class:`RunError` naming the process that holds the lock, if one does."""
        pid = self.holder()
        if pid is not None:
            raise RunError(self._message(pid))

    def acquire(self) -> Claim:
        """Make the folder if need be and take the lock; the :class:`Claim` of what was made."""
        claim = Claim.making(self.folder)
        for _ in range(20):  # the file may be removed under us by a holder discarding its new folder
            self.folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                pid = self._pid(fd) or -1
                os.close(fd)
                claim.discard()
                raise RunError(self._message(pid)) from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except OSError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                self._fd = fd
                return claim
            os.close(fd)
        raise RunError(f"could not lock {self.folder}: its lock file keeps changing")

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)  # closing drops the flock; the file stays (removing it would race)
            self._fd = None

    @staticmethod
    def _pid(fd: int) -> int | None:
        with contextlib.suppress(OSError, ValueError):
            return int(os.pread(fd, 32, 0).split()[0])
        return None

    def _message(self, pid: int) -> str:
        who = f"process {pid}" if pid > 0 else "another process"
        command = ""
        with contextlib.suppress(OSError):
            command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        return (f"{self.folder} is in use by {who}{f' ({command[:120]})' if command else ''}: one process writes a run "
                "folder; wait for it to end (or stop it) and resume, or choose another --name")


class RunFolder:
    """The files of one run; ``lead=False`` makes every write a no-op (other processes)."""

    def __init__(self, run_dir, lead: bool, config, env_name: str, obs_size: int, action_size: int,
                 seeds: list[int] | None = None, claim: Claim | None = None):
        self.dir = Path(run_dir)
        self.seeds = [config.train.seed] if seeds is None else list(seeds)
        self.lead = lead
        self.config = config
        self.env_name = env_name
        self.sizes = (int(obs_size), int(action_size))
        self.rows: list[dict] = []
        self.commands: list[str] = []
        self._csv = self._tb = None
        self._purge_step = None
        self.claim = claim
        """what this run made (:class:`Claim`), which :meth:`discard` removes while the run has no
        progress; given by :class:`xuav_jax.sac.run.Run`, which made the folder to lock it, else
        made by :meth:`start`"""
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
        if resume:  # every process reads the checkpoint (a shared folder)
            ts, meta = ckpt.load_checkpoint(self.checkpoint, carry[0], *self.sizes)
            if meta.get("seeds", [self.config.train.seed]) != self.seeds:
                raise ckpt.CheckpointError(f"checkpoint {self.checkpoint} holds seeds {meta.get('seeds')}, not {self.seeds}")
            templates = {"env_state": carry[1], "buffer": carry[2]}
            if meta.get("best"):
                templates["best"] = selector.stacked_template(ts)
            trees = ckpt.load_trees(self.checkpoint, templates) if meta.get("exact", False) else {}
            carry = (ts, trees.get("env_state", carry[1]), trees.get("buffer", carry[2]))
            selector.restore(meta["selection"], trees.get("best"))
            wall = float(meta.get("wall_clock_s", 0.0))
            self.commands = list(meta.get("commands", []))
            steps = int(meta["env_steps"])
            self.rows = [r for r in self._read_csv() if int(r["env_steps"]) <= steps]
            ckpt.forget_read()
        else:
            wall = 0.0
        self.commands.append(command)
        if not self.lead:
            return carry, wall
        if self.claim is None:
            self.claim = Claim.making(self.dir)
        for i in range(len(self.seeds)):
            self.seed_dir(i).mkdir(exist_ok=True)
        for stale in self.dir.glob("**/.*.tmp"):  # writes a kill interrupted
            stale.unlink(missing_ok=True)
        if not resume:
            self.save(carry, selector, wall)
        self._write_csv()
        atomic_write_bytes(self.dir / "config.json",
                                (json.dumps({"env_name": self.env_name, **tree.to_dict(self.config)}, indent=2) + "\n").encode())
        # purge_step drops the events an abandoned run wrote after the checkpoint
        steps = int(np.asarray(carry[0].env_steps).reshape(-1)[0])
        self._purge_step = steps + 1 if resume else None
        if resume:  # and the files themselves lose them, for readers other than TensorBoard
            for events in sorted(self.dir.glob("events.out.tfevents.*")):
                truncate_events(events, steps + 1)
        self._csv = (self.dir / "progress.csv").open("a", newline="")
        return carry, wall

    def keep(self) -> None:
        """The run holds progress (its first call has ended): :meth:`discard` leaves the folder from now on."""
        if self.claim is not None:
            self.claim.keep()

    def discard(self) -> str:
        """Remove the folder if this run made it and has no progress yet (:meth:`keep`): a run
        stopped or failed before its first call ended holds nothing a resume needs (the same seed
        remakes it).  What was done, in words."""
        self.close()
        if not (self.lead and self.claim is not None and self.claim.made is not None):
            return f"{self.checkpoint} is kept" if self.lead and self.checkpoint.is_file() else ""
        return self.claim.discard()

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
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(str(self.dir), purge_step=self._purge_step)
        for k, v in row.items():
            if k not in ("seed", "iteration", "env_steps") and not (isinstance(v, float) and math.isnan(v)):
                self._tb.add_scalar(prefix + k, v, row["env_steps"])
        return row

    def write_json(self, name: str, payload, seed_index: int | None = None) -> None:
        """``name`` in the folder, or in seed ``seed_index``'s folder."""
        if self.lead:
            folder = self.dir if seed_index is None else self.seed_dir(seed_index)
            atomic_write_bytes(folder / name, (json.dumps(payload, indent=1) + "\n").encode())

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

    def _read_csv(self) -> list[dict]:
        """The whole rows of ``progress.csv``, up to the first damaged one (a row cut by a kill or
        a disk, stray bytes): a resume cuts the log back there.  A header that is not this
        version's is refused (:class:`RunError`), as nothing after it can be read."""
        path = self.dir / "progress.csv"
        if not path.is_file():
            return []
        lines = path.read_bytes().split(b"\n")
        try:
            header = next(csv.reader([lines[0].decode()]))
        except (UnicodeDecodeError, csv.Error, StopIteration):
            header = None
        if header != list(CSV_FIELDS):
            raise RunError(f"{path} is damaged or of another version (its header is not {','.join(CSV_FIELDS[:3])},...): "
                           f"move it away to resume with the log restarted from the checkpoint")
        rows = []
        for line in lines[1:]:
            try:
                values = next(csv.reader([line.decode()]), None)
            except (UnicodeDecodeError, csv.Error):
                break
            if values is None:
                continue  # an empty line: the end of the file
            if len(values) != len(CSV_FIELDS):
                break
            row = dict(zip(CSV_FIELDS, values))
            try:
                int(row["seed"]), int(row["env_steps"]), float(row["wall_clock_s"]), float(row["success_rate"] or "nan")
            except ValueError:
                break
            rows.append(row)
        return rows

    def _write_csv(self) -> None:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_bytes(self.dir / "progress.csv", buf.getvalue().encode())


def plot_curve(curve: dict, path: Path, title: str, evals: list[dict] | None = None) -> None:
    """Success rate per log point (and its running mean) against wall clock, with the evaluations."""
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
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def truncate_events(path: Path, below_step: int) -> int:
    """Rewrite the TensorBoard events file ``path`` without the events at ``step >= below_step``
    (what a killed run wrote after the checkpoint a resume starts from); returns how many went.
    Records are TFRecord frames (length, masked CRC-32C, an ``Event`` proto, masked CRC-32C),
    copied whole, their CRCs with them."""
    import struct

    from tensorboardX.proto.event_pb2 import Event

    data, kept, dropped, i = path.read_bytes(), bytearray(), 0, 0
    while i + 12 <= len(data):
        (n,) = struct.unpack("<Q", data[i:i + 8])
        frame = data[i:i + 12 + n + 4]
        if len(frame) < 12 + n + 4:
            break  # a record cut by a kill: dropped with what follows
        event = Event.FromString(frame[12:12 + n])
        if event.step >= below_step and not event.HasField("file_version"):
            dropped += 1
        else:
            kept += frame
        i += 12 + n + 4
    if dropped or i != len(data):
        atomic_write_bytes(path, bytes(kept))
    return dropped
