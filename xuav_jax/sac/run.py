"""The one front door of every training: :class:`Run` owns a run folder ``<runs-dir>/<name>/``.

``train`` and ``release seeds`` (and any other caller) are parse -> ``Run`` -> progress printing::

    run = Run("runs", "my-run")                      # the name checked
    config = ...  # a resume starts from the run's own config, run.stored()["config"]
    result = run.train(config, env_name="suburban", resume=True, progress_fn=show)

Before any work :meth:`Run.train` makes the checks a run needs, as Brax's ``train()`` checks
its own preconditions, so no command has to and none can drift from another:

* the recipe (:func:`preflight`): the config tree's own checks (a budget that never reaches
  ``learning_starts``, a replay smaller than a batch, a network width of 0, ...), the split over
  devices, the replay buffers fitting the device, the disk holding two checkpoints;
* the folder: writable; holding no symbolic link; not written by another process
  (:class:`~xuav_jax.sac.run_folder.FolderLock`, held from here to the end, refusals naming the
  holder); a fresh run only where no trace of a run is (either checkpoint, the logs, the
  result, a policy: :func:`~xuav_jax.sac.run_folder.traces`), a resume only where a whole
  checkpoint is, and only with the changes :data:`RESUMABLE` allows.

Every refusal is a :class:`~xuav_jax.errors.UserError` (one line, exit 2 in a command), raised
before an env is built or anything compiled.  A run stopped or failed before its first training
call ended leaves no folder it made (nor its lock file).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from xuav_jax import signals, tree
from xuav_jax.files import NAME_MAX, check_free_space
from xuav_jax.sac import checkpoint as ckpt
from xuav_jax.sac.run_folder import FolderLock, RunError, check_no_links, traces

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
    device = jax.devices()[0] if mesh is None else mesh.devices.flat[0]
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
    other than 0 of a multi-host run, which reads but neither locks nor writes)."""

    def __init__(self, runs_dir, name: str, lead: bool = True):
        self.dir = Path(runs_dir) / check_name(name)
        self.lead = lead
        self.lock = FolderLock(self.dir)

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

    def train(self, config, *, env_name: str | None = None, seeds: list[int] | None = None, resume: bool | None = False,
              mesh=None, progress_fn=None, command: str = "", before_training=None, notify=None) -> dict:
        """Check, lock, build the envs and train (:func:`xuav_jax.sac.loop.run_training`); the result.

        ``resume``: True continues the folder's run (its checkpoint must be whole and of this
        recipe), False starts one (the folder must hold no trace of a run), None does whichever
        the folder asks for (``release seeds``: a checkpoint is resumed, an empty folder started,
        traces without a checkpoint refused).  ``before_training(resuming, meta)`` is called once
        every check has passed, before the envs are built (a command prints its opening line
        there); ``notify(line)`` hears what a resume kept aside (damaged logs).
        """
        from xuav_jax.sac.loop import make_environments, run_training

        seeds = [config.train.seed] if seeds is None else [int(s) for s in seeds]
        env_name = env_name or config.env.scene
        need = preflight(config, len(seeds), mesh, obs_size=2 if env_name == "toy" else None)
        if self.lead:
            self._check_writable(2 * need)
            check_no_links(self.dir)
            self.lock.refuse_if_held()
        resuming = self._resuming(resume)
        meta = self.check_resume(config, seeds) if resuming else None
        claim = self.lock.acquire() if self.lead else None
        stop = signals.active()
        if stop is not None and claim is not None:
            stop.on_abort(claim.discard)  # a stop while the envs build: the folder made for the lock goes
        try:
            if self.lead:  # again, holding the lock: another process may have written it meanwhile
                if self._resuming(resume) != resuming:
                    raise RunError(f"{self.dir} changed while this run started; start it again")
                if resuming:
                    meta = self.check_resume(config, seeds)
            if before_training is not None:
                before_training(resuming, meta)
            env, select_env, selection_name = make_environments(env_name, config)
            return run_training(env, config, self.dir, env_name=env_name, seeds=seeds, select_env=select_env,
                                selection_name=selection_name, resume=resuming, mesh=mesh, progress_fn=progress_fn,
                                command=command, claim=claim, notify=notify)
        except BaseException:
            if claim is not None:
                claim.discard()  # a no-op once the run holds progress
            raise
        finally:
            if stop is not None and claim is not None:
                stop.forget(claim.discard)
            self.lock.release()

    def _resuming(self, resume: bool | None) -> bool:
        if resume is None and os.path.lexists(self.checkpoint):
            return True
        if resume:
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
