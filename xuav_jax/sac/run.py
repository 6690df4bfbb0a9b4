"""The one front door of every training: :class:`Run` owns a run folder ``<runs-dir>/<name>/``
from its name to its end: the checks, the claim (what the run made), the lock, the resume rule,
the discard of a folder nothing was trained in, and (through its
:class:`~xuav_jax.sac.run_folder.RunFolder`) the files.

``train`` and ``release seeds`` (and any other caller, tests and experiments included) are
parse -> ``Run`` -> progress printing::

    run = Run("runs", "my-run")                      # the name checked
    config = ...  # a resume starts from the run's own config, run.stored()["config"]
    result = run.train(config, env_name="suburban", resume="always", progress_fn=show)

``resume`` is one of :data:`RESUME`: ``"never"`` starts a run (the folder must hold no trace of
one), ``"always"`` continues the folder's run, ``"if-checkpoint"`` does whichever the folder
asks for (``release seeds``).

Before any work :meth:`Run.train` makes the checks a run needs, as Brax's ``train()`` checks
its own preconditions, so no command has to and none can drift from another:

* the recipe (:func:`preflight`): the config tree's own checks (a budget that never reaches
  ``learning_starts``, a replay smaller than a batch, a network width of 0, ...), the split over
  devices, the replay buffers fitting the device, the disk holding two checkpoints;
* the folder: writable; holding no symbolic link; not written by another process (an exclusive
  ``fcntl.flock`` on ``<run>/.lock``, held from here to the end, refusals naming the holder); a
  fresh run only where no trace of a run is (either checkpoint, the logs, the result, a policy:
  :func:`~xuav_jax.sac.run_folder.traces`), a resume only where a whole checkpoint is, of the
  same seeds and with only the changes :data:`RESUMABLE` allows (:meth:`Run.check_resume`, the
  one place that rule lives), made for the env's sizes.

Every refusal is a :class:`~xuav_jax.errors.UserError` (one line, exit 2 in a command), raised
before an env is built or anything compiled.  A run stopped or failed before its first training
call ended leaves no folder it made (nor its lock file): :meth:`Run.train` registers its one
discard with the signal handling and calls it on a failure.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import stat
import tempfile
from pathlib import Path

from xuav_jax import signals, tree
from xuav_jax.errors import UserError
from xuav_jax.files import NAME_MAX, check_free_space, open_regular
from xuav_jax.sac import checkpoint as ckpt
from xuav_jax.sac.run_folder import RunError, RunFolder, check_no_links, traces

RESUME = ("never", "always", "if-checkpoint")
"""what :meth:`Run.train` does with the folder: ``"never"`` starts a run (the folder holds no
trace of one), ``"always"`` continues the folder's run (its checkpoint whole and of this
recipe), ``"if-checkpoint"`` continues a checkpoint's run and starts one in an empty folder
(traces without a checkpoint are refused)"""
LOCK = ".lock"
"""the lock file's name in a run folder"""

RESUMABLE = ("train.time_budget_s", "train.checkpoint_every_s")
"""the config fields a resume may change: neither changes the policy the run ends with"""
CHECKPOINT_SLACK = 64 << 20
"""bytes a checkpoint holds beyond its replay buffers (networks, optimiser states, env states), at most"""


def check_name(name: str) -> str:
    """``name`` if it is a plain folder name (no ``/`` or ``\\``, not ``.``-first, at most
    :data:`~xuav_jax.files.NAME_MAX` bytes); else :class:`RunError`."""
    if not isinstance(name, str) or not name or name in (".", "..") or "/" in name or "\\" in name or name.startswith("."):
        raise RunError(f"--name {name!r} must be a plain folder name inside --runs-dir (no '/', not starting with '.')")
    if len(os.fsencode(name)) > NAME_MAX:
        raise RunError(f"--name is {len(os.fsencode(name))} bytes long; a folder name has at most {NAME_MAX}")
    return name


def preflight(config, num_seeds: int = 1, mesh=None, obs_size: int | None = None) -> int:
    """Check that ``config`` (a config tree) can train ``num_seeds`` seeds on ``mesh``'s devices
    (default: the first device): :class:`~xuav_jax.tree.ConfigError`,
    :class:`~xuav_jax.parallel.DeviceError` otherwise.  Returns the estimated checkpoint size in bytes."""
    import jax

    from xuav_jax.sac.replay import check_replay_fits, replay_bytes
    from xuav_jax.sac.training import check_split
    from xuav_jax.sim.features import NUM_ACTIONS

    tree.validate(config)
    devices = 1 if mesh is None else mesh.size
    # this process's first device of the mesh (another process's has no memory stats to read here)
    device = jax.devices()[0] if mesh is None else next(
        (d for d in mesh.devices.flat if d.process_index == jax.process_index()), mesh.devices.flat[0])
    check_split(config.train, config.sac, devices)
    obs_size = obs_size or config.env.camera.layout.num_features
    check_replay_fits(config.train.replay_capacity // devices, num_seeds, obs_size, NUM_ACTIONS, device)
    return ckpt.checkpoint_bytes(num_seeds * CHECKPOINT_SLACK, num_seeds * replay_bytes(config.train.replay_capacity, obs_size, NUM_ACTIONS))


_MISSING = object()


def _flat(d, prefix: str = "") -> dict:
    """``{"train.num_envs": 8, ...}`` of a nested config dict (as JSON holds it)."""
    if not isinstance(d, dict):
        return {prefix[:-1]: d} if prefix else {}
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


class Run:
    """A run folder ``<runs_dir>/<name>`` and what may be done in it (``lead=False``: a process
    other than 0 of a multi-host run, which reads but neither locks nor writes).

    One writer per folder: an exclusive ``fcntl.flock`` on ``<folder>/.lock``, which holds the
    holder's process id.  The kernel releases it when the holder ends (a crash, SIGKILL), so a
    dead holder never blocks; a live one is refused in one line naming it.  The lock file is
    opened with ``O_NOFOLLOW`` and must be a regular file: a link, a folder or a file the
    process may not write is refused in one line, and nothing else is ever written."""

    def __init__(self, runs_dir, name: str, lead: bool = True):
        self.dir = Path(runs_dir) / check_name(name)
        self.lead = lead
        self._lock_fd: int | None = None
        self._made: Path | None = None
        """the outermost folder this run made (the run folder, or a runs folder above it), which
        :meth:`_discard` removes until the run holds progress (:meth:`_keep`)"""
        self._files: RunFolder | None = None

    @property
    def checkpoint(self) -> Path:
        return self.dir / ckpt.CHECKPOINT

    def holds_run(self) -> bool:
        """Whether the folder holds any trace of a run (:func:`~xuav_jax.sac.run_folder.traces`),
        which a fresh run would overwrite or mix with its own."""
        return bool(traces(self.dir))

    def stored(self) -> dict:
        """The checkpoint's metadata (its digest checked); :class:`RunError` when there is none, or
        the folder holds a symbolic link (nothing is read through one either)."""
        if os.path.isdir(self.dir):
            check_no_links(self.dir)
        if not os.path.lexists(self.checkpoint):
            raise RunError(f"no checkpoint to resume at {self.checkpoint}{ckpt.offer_previous(self.checkpoint)}")
        return ckpt.read_checkpoint_meta(self.checkpoint)

    def check_resume(self, config, seeds: list[int]) -> dict:
        """The checkpoint's metadata, if ``config`` and ``seeds`` continue its run: the same seeds,
        and no field changed but :data:`RESUMABLE`; else :class:`RunError` naming what differs."""
        meta = self.stored()
        if meta.get("seeds", [meta.get("config", {}).get("train", {}).get("seed")]) != list(seeds):
            raise RunError(f"{self.dir} holds a run of seeds {meta.get('seeds')}, not {list(seeds)}: choose another --name")
        stored, given = _flat(meta.get("config")), _flat(json.loads(json.dumps(tree.to_dict(config))))
        changed = [path for path in dict.fromkeys([*given, *stored])
                   if path not in RESUMABLE and given.get(path, _MISSING) != stored.get(path, _MISSING)]
        if changed:
            raise RunError(f"{self.dir} holds another run: resuming it, {', '.join(changed[:6])}{' ...' if len(changed) > 6 else ''} "
                           f"would change its recipe (only {', '.join(RESUMABLE)} may change): start a new run (another --name)")
        return meta

    def holder(self) -> int | None:
        """The process id holding the folder's lock now, or None (no lock file, one that is not a
        regular file, or nobody holds it).  Creates nothing."""
        try:
            fd = open_regular(self.dir / LOCK, os.O_RDONLY)
        except UserError:
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return _pid(fd) or -1
        else:
            fcntl.flock(fd, fcntl.LOCK_UN)
            return None
        finally:
            os.close(fd)

    @contextlib.contextmanager
    def locked(self):
        """Hold the folder's lock for a ``with`` block, making the folder if need be (it stays):
        :class:`RunError` naming the holder if another process holds it.  :meth:`train` holds it
        from its checks to its end; this is for a tool that must have the folder alone."""
        self._acquire()
        try:
            yield self
        finally:
            self._release()

    def train(self, config, *, env_name: str | None = None, seeds: list[int] | None = None, resume: str = "never",
              mesh=None, progress_fn=None, command: str = "", before_training=None, notify=None) -> dict:
        """Check, lock, build the envs and train (the host loop, :mod:`xuav_jax.sac.loop`); the result.

        ``resume``: one of :data:`RESUME`.  ``seeds``: trained together in one program (default
        ``train.seed`` alone).  ``progress_fn(rows, points)``: called after every training call
        with its CSV rows (one per seed) and the evaluation points, if one ran.
        ``before_training(resuming, meta)`` is called once every check has passed, before the
        envs are built (a command prints its opening line there); ``notify(line)`` hears what a
        resume kept aside (damaged logs; default ``warnings.warn``).  Raises a
        :class:`~xuav_jax.errors.UserError` for a refusal, :class:`~xuav_jax.sac.loop.NonFiniteError`
        and :class:`~xuav_jax.sac.loop.Interrupted` (a stop signal once the run held progress).
        """
        import jax

        from xuav_jax.sac import loop

        if resume not in RESUME:
            raise ValueError(f"resume={resume!r}: one of {', '.join(map(repr, RESUME))}")
        seeds = [config.train.seed] if seeds is None else [int(s) for s in seeds]
        env_name = env_name or config.env.scene
        need = preflight(config, len(seeds), mesh, obs_size=2 if env_name == "toy" else None)
        if self.lead:
            self._check_writable(2 * need)
            check_no_links(self.dir)
            self._refuse_if_held()
        resuming = self._resuming(resume)
        meta = self.check_resume(config, seeds) if resuming else None
        self._made = self._files = None
        installed = signals.active()  # a command's; library use gets one for the run
        with contextlib.nullcontext(installed) if installed else signals.Stopper() as stop:
            if self.lead:
                with stop.lock:  # a stop waits until what the lock made is claimed, and then removes it
                    self._acquire()
            stop.on_abort(self._discard)  # stopped before the first call ends: what this run made goes
            try:
                if self.lead:  # again, holding the lock: another process may have written it meanwhile
                    if self._resuming(resume) != resuming:
                        raise RunError(f"{self.dir} changed while this run started; start it again")
                    if resuming:
                        meta = self.check_resume(config, seeds)
                if before_training is not None:
                    before_training(resuming, meta)
                env, select_env, selection_name = loop.make_environments(env_name, config)
                if resuming:  # a checkpoint of another env's sizes, before anything compiles
                    ckpt.read_checkpoint_meta(self.checkpoint, env.observation_size, env.action_size)
                writes = self.lead and jax.process_index() == 0  # process 0 alone writes the files
                self._files = RunFolder(self.dir, writes, config, env_name, env.observation_size, env.action_size, seeds,
                                        notify=notify)
                return loop._run_training(env, config, self._files, stop, kept=self._keep, mesh=mesh, select_env=select_env,
                                          selection_name=selection_name, resume=resuming, progress_fn=progress_fn,
                                          command=command)
            except BaseException:
                with stop.lock:
                    self._discard()  # failed before the first call ended; a no-op once the run holds progress
                raise
            finally:
                stop.forget(self._discard)
                stop.abort_mode()
                self._release()

    def _keep(self) -> None:
        """The run holds progress (its first call has ended): :meth:`_discard` leaves the folder from now on."""
        self._made = None

    def _discard(self) -> str:
        """Close the run's files and remove the folder if this run made it and holds no progress yet
        (:meth:`_keep`): a run stopped or failed before its first call ended holds nothing a resume
        needs (the same seed remakes it).  What was done, in words ("" when nothing)."""
        if self._files is not None:
            self._files.close()
        made, self._made = self._made, None
        if made is not None:
            shutil.rmtree(made, ignore_errors=True)
            return f"removed {made}, which it had made"
        return f"{self.checkpoint} is kept" if self._files is not None and self._files.lead and self.checkpoint.is_file() else ""

    def _resuming(self, resume: str) -> bool:
        if resume == "if-checkpoint" and os.path.lexists(self.checkpoint):
            return True
        if resume == "always":
            self.stored()  # "no checkpoint to resume", or a damaged one, before any work
            return True
        found = traces(self.dir) if self.lead else []
        if found:
            listed = ", ".join(found[:4]) + (", ..." if len(found) > 4 else "")
            if os.path.lexists(self.checkpoint):
                raise RunError(f"{self.dir} already holds a run ({listed}); pass --resume to continue it "
                               "or choose another --name")
            raise RunError(f"{self.dir} holds files of an earlier run ({listed}) but no {ckpt.CHECKPOINT}, so a fresh run would "
                           f"overwrite them and --resume has nothing to continue: choose another --name"
                           f"{ckpt.offer_previous(self.checkpoint, then='pass --resume')}")
        return False

    def _refuse_if_held(self) -> None:
        pid = self.holder()
        if pid is not None:
            raise RunError(self._in_use(pid))

    def _acquire(self) -> None:
        """Make the folder if need be (claiming what was made: :attr:`_made`) and take the lock;
        a refusal removes what was made."""
        missing = [p for p in (self.dir, *self.dir.parents) if not p.exists()]
        self.dir.mkdir(parents=True, exist_ok=True)
        self._made = missing[-1] if missing else None
        path = self.dir / LOCK
        for _ in range(20):  # the file may be removed under us by a holder discarding its new folder
            self.dir.mkdir(parents=True, exist_ok=True)
            try:
                fd = open_regular(path, os.O_RDWR | os.O_CREAT, what=f"the lock file {path}")
            except UserError as e:
                self._discard()
                raise RunError(str(e)) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                pid = _pid(fd) or -1
                os.close(fd)
                self._discard()
                raise RunError(self._in_use(pid)) from None
            try:
                here, opened = os.lstat(path), os.fstat(fd)
                same = (here.st_dev, here.st_ino) == (opened.st_dev, opened.st_ino) and stat.S_ISREG(here.st_mode)
            except OSError:
                same = False
            if same:
                try:
                    os.ftruncate(fd, 0)
                    os.write(fd, f"{os.getpid()}\n".encode())
                except OSError as e:
                    os.close(fd)
                    self._discard()
                    raise RunError(f"cannot write the lock file {path}: {e.strerror or e}") from None
                self._lock_fd = fd
                return
            os.close(fd)
        raise RunError(f"could not lock {self.dir}: its lock file keeps changing")

    def _release(self) -> None:
        if self._lock_fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._lock_fd)  # closing drops the flock; the file stays (removing it would race)
            self._lock_fd = None

    def _in_use(self, pid: int) -> str:
        who = f"process {pid}" if pid > 0 else "another process"
        command = ""
        with contextlib.suppress(OSError):
            command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        return (f"{self.dir} is in use by {who}{f' ({command[:120]})' if command else ''}: one process writes a run "
                "folder; wait for it to end (or stop it) and resume, or choose another --name")

    def _check_writable(self, need: int) -> None:
        base = Path(os.path.abspath(self.dir))
        while not os.path.lexists(base) and base != base.parent:
            base = base.parent
        what = f"the run folder {self.dir}"
        if not base.is_dir():
            raise RunError(f"cannot write to {what}: {base} is not a folder")
        try:  # a probe file, removed at once (permissions alone do not tell: root may not write /proc)
            fd, probe = tempfile.mkstemp(dir=base, prefix=".xuav-write-probe-")
            os.close(fd)
            os.unlink(probe)
        except OSError as e:
            raise RunError(f"cannot write to {what}: {base} is not writable ({e.strerror or e})") from None
        # a save removes the checkpoint before the last, then writes the next beside the last
        have = sum(p.stat().st_size for p in (self.checkpoint, ckpt.previous_checkpoint(self.checkpoint)) if p.is_file())
        check_free_space(base, max(need - have, 1 << 20), f"{what} (two checkpoints of about {need / 2 / 2**20:,.0f} MiB)")


def _pid(fd: int) -> int | None:
    """The process id a lock file holds (None if unreadable)."""
    with contextlib.suppress(OSError, ValueError):
        return int(os.pread(fd, 32, 0).split()[0])
    return None
