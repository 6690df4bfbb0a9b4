"""Data parallelism over devices and hosts: a 1-D device mesh, per-device programs, multi-host start.

Training, evaluation and the env benchmark split their parallel envs (and training its replay
buffer and every gradient batch) over the devices of a 1-D :class:`jax.sharding.Mesh` whose
one axis is :data:`AXIS`; per-device code runs under ``jax.shard_map`` and combines results
with ``lax.psum``/``lax.pmean`` over that axis.  On one device the same per-device code runs
under plain ``jit``, every collective the identity (:class:`DataParallel`).

Several hosts: every process calls :func:`initialize_distributed` (``jax.distributed``) before
any other JAX call; ``jax.devices()`` then lists every host's devices and a mesh built from
them spans all hosts.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from xuav_jax.errors import UserError

AXIS = "devices"
"""Name of the mesh axis the envs, the replay buffer and the batches are split over."""

REPLICATED = PartitionSpec()
SPLIT = PartitionSpec(AXIS)  # leading axis split over the devices


class DeviceError(UserError):
    """A device count that cannot work (too many, or not dividing a size); one-line message."""


def device_mesh(devices: int | None = None, *, local: bool = False) -> Mesh:
    """A 1-D mesh over the first ``devices`` devices (``None``: all of them).

    ``local=True`` uses this process's devices only (evaluation and benchmarks, which do not
    span hosts).  With several processes, training uses every device of every host.
    """
    available = jax.local_devices() if local else jax.devices()
    n = len(available) if devices is None else int(devices)
    kind = available[0].platform
    if n < 1:
        raise DeviceError(f"--devices must be >= 1, got {n}")
    if n > len(available):
        hint = (" (on CPU, XLA_FLAGS=--xla_force_host_platform_device_count=N makes N)" if kind == "cpu" else "")
        raise DeviceError(f"--devices {n} but only {len(available)} {kind} device(s) are present{hint}")
    if not local and jax.process_count() > 1 and n != len(available):
        raise DeviceError(f"--devices {n}: a run over {jax.process_count()} processes uses all {len(available)} devices")
    return Mesh(np.asarray(available[:n]), (AXIS,))


class DataParallel:
    """Per-device programs over a 1-D mesh: ``jit(shard_map(f))`` and the collectives ``f`` uses.

    ``f`` is written for one device's share (``num_envs / D`` envs, ...).  On a one-device mesh
    ``jit`` compiles ``f`` as it is, with no ``shard_map`` and every collective the identity:
    XLA keeps even one-device all-reduces, which would split fusions and change round-off,
    so one device runs exactly the program it always ran.
    """

    def __init__(self, mesh: Mesh):
        self.mesh = mesh
        self.size = mesh.size

    def jit(self, fn, in_specs, out_specs, **jit_kwargs):
        """``fn`` jitted over the mesh; outputs are placed by ``out_specs`` (a prefix tree of specs)."""
        if self.size == 1:
            is_spec = lambda x: isinstance(x, PartitionSpec)  # noqa: E731
            out = jax.tree.map(lambda spec: NamedSharding(self.mesh, spec), out_specs, is_leaf=is_spec)
            return jax.jit(fn, out_shardings=out, **jit_kwargs)
        # check_vma=False: MJX's own loops make constants inside a step, which shard_map's
        # replication typing rejects in a device-split carry.  So gradients are the local ones
        # (no implicit psum) and callers average them with pmean; tests check replicas agree.
        sm = jax.shard_map(fn, mesh=self.mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False)
        return jax.jit(sm, **jit_kwargs)

    def pmean(self, tree):
        """Mean over the devices (every device gets it)."""
        return tree if self.size == 1 else jax.lax.pmean(tree, AXIS)

    def psum(self, tree):
        """Sum over the devices (every device gets it)."""
        return tree if self.size == 1 else jax.lax.psum(tree, AXIS)

    def psum_scatter(self, x):
        """Sum over the devices of ``x`` ``(n, ...)``; device ``d`` keeps rows ``[d n / D, (d + 1) n / D)``."""
        return x if self.size == 1 else jax.lax.psum_scatter(x, AXIS, scatter_dimension=0, tiled=True)

    def index(self):
        """This device's position ``d`` on the mesh axis."""
        return 0 if self.size == 1 else jax.lax.axis_index(AXIS)

    def own(self, x: jax.Array) -> jax.Array:
        """This device's rows of ``x``, an array every device holds whole.

        Device ``d`` takes rows ``[d n / D, (d + 1) n / D)``, the rows its envs hold, so a global
        random draw made on every device is cut the way the envs are.
        """
        if self.size == 1:
            return x
        n_local = x.shape[0] // self.size
        return jax.lax.dynamic_slice_in_dim(x, jax.lax.axis_index(AXIS) * n_local, n_local)


DISTRIBUTED_ENV = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")


def initialize_distributed(coordinator_address: str | None = None, num_processes: int | None = None,
                           process_id: int | None = None) -> bool:
    """``jax.distributed.initialize`` when a multi-process run is asked for; returns whether it was.

    Each argument falls back to its environment variable (:data:`DISTRIBUTED_ENV`).  Nothing
    set: a single-process run, nothing happens.  Must run before any other JAX call.
    """
    env = os.environ
    coordinator_address = coordinator_address or env.get("JAX_COORDINATOR_ADDRESS") or None
    try:
        if num_processes is None and env.get("JAX_NUM_PROCESSES"):
            num_processes = int(env["JAX_NUM_PROCESSES"])
        if process_id is None and env.get("JAX_PROCESS_ID"):
            process_id = int(env["JAX_PROCESS_ID"])
    except ValueError:
        raise DeviceError("JAX_NUM_PROCESSES and JAX_PROCESS_ID must be integers") from None
    given = {"--coordinator-address": coordinator_address, "--num-processes": num_processes, "--process-id": process_id}
    if all(v is None for v in given.values()) or num_processes == 1:
        return False
    missing = [flag for flag, v in given.items() if v is None]
    if missing:
        raise DeviceError(f"a multi-process run needs {', '.join(missing)} too (or JAX_COORDINATOR_ADDRESS, "
                          "JAX_NUM_PROCESSES, JAX_PROCESS_ID)")
    if num_processes < 1 or not 0 <= process_id < num_processes:
        raise DeviceError(f"--process-id must be in [0, {num_processes}) and --num-processes >= 1")
    jax.distributed.initialize(coordinator_address, num_processes, process_id)
    return True
