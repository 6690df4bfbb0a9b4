"""What machine a result came from, and (optionally) pinning XLA:CPU numerics across CPUs.

``fingerprint()`` is a small dict a policy card or results file can record: CPU model, the ISA
extensions XLA:CPU can use, logical CPUs usable by this process, jax/jaxlib versions, backend
and ``XLA_FLAGS``.  It reads ``/proc/cpuinfo`` (Linux; elsewhere the fields are ``None``) and
reads jax for the version and backend fields (``backend=False`` leaves the backend uninitialised).

``pin_cpu_numerics(env)`` adds the XLA flags measured in experiments/results/repro_cpu.md to
``env["XLA_FLAGS"]`` (default ``os.environ``), keeping every flag already there and never
adding one twice.  XLA reads ``XLA_FLAGS`` once, when the backend initialises, so it must be
called BEFORE the first jax computation (importing jax is fine; creating an array is not).
See its docstring for what it does and does not guarantee.
"""

from __future__ import annotations

import os
import platform
import re
from importlib import metadata

import jax
import jaxlib

ISA_FLAGS = (
    "sse4_2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512dq", "avx512cd", "avx512bw", "avx512vl",
    "avx512ifma", "avx512vbmi", "avx512_vbmi2", "avx512_vnni", "avx512_bf16", "avx512_fp16", "avx_vnni",
    "amx_bf16", "amx_tile", "amx_int8", "amx_fp16",
)
"""The /proc/cpuinfo flags that decide which code XLA:CPU's LLVM backend and its kernel
libraries (Eigen, XNNPACK, oneDNN) may pick."""

PINNED_ISA = "AVX2"
"""The ``--xla_cpu_max_isa`` level :func:`pin_cpu_numerics` sets: what every x86-64 server of
the last decade (Intel Haswell+, AMD Zen 1+) has."""

PIN_FLAGS = (f"--xla_cpu_max_isa={PINNED_ISA}", "--xla_cpu_experimental_ynn_fusion_type=")
"""The flags :func:`pin_cpu_numerics` adds (experiments/results/repro_cpu.md: what each changes
and costs).  The second, with its empty value, keeps matrix products out of YNNPACK, which picks
its kernels from the host CPU at run time and ignores ``xla_cpu_max_isa``; XLA then runs them
through the Eigen kernels built into jaxlib."""


PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "optax", "numpy")
"""Packages whose version changes the bits of a training run."""


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def cpuinfo() -> tuple[str | None, list[str] | None]:
    """The CPU model name and its /proc/cpuinfo flags (``None`` each where unreadable)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            text = f.read()
    except OSError:
        return None, None
    model = re.search(r"^model name\s*:\s*(.+)$", text, re.M)
    flags = re.search(r"^flags\s*:\s*(.+)$", text, re.M)
    return (model.group(1).strip() if model else None), (flags.group(1).split() if flags else None)


def cpu_id() -> str | None:
    """``"<vendor> family F model M stepping S"`` from /proc/cpuinfo (None where unreadable): what
    "the same CPU model" means for bit-for-bit results (the model name alone, "AMD EPYC" on a
    virtual machine, covers several generations)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            text = f.read()
    except OSError:
        return None
    fields = {k: re.search(rf"^{k}\s*:\s*(.+)$", text, re.M) for k in ("vendor_id", "cpu family", "model", "stepping")}
    if not all(fields.values()):
        return None
    vendor, family, model, stepping = (m.group(1).strip() for m in fields.values())
    return f"{vendor} family {family} model {model} stepping {stepping}"


def usable_cpus() -> int:
    """Logical CPUs this process may run on (its affinity mask, e.g. under ``taskset``)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def fingerprint(backend: bool = True) -> dict:
    """The machine and software that produced a result (JSON-ready).

    Keys: ``cpu_model``, ``cpu_id`` (:func:`cpu_id`), ``machine`` (``x86_64``...), ``isa`` (the :data:`ISA_FLAGS` this CPU
    has, in that order; ``None`` where /proc/cpuinfo is unreadable), ``cpu_count`` (logical
    CPUs of the host), ``usable_cpus`` (of this process), ``jax``, ``jaxlib``, ``backend``
    (``jax.default_backend()``; ``None`` when ``backend=False``, which leaves jax
    uninitialised so :func:`pin_cpu_numerics` can still act), ``xla_flags`` (``XLA_FLAGS`` or
    ``""``), ``packages`` (versions of :data:`PACKAGES`, ``None`` if not installed).
    """
    model, flags = cpuinfo()
    have = set(flags or ())
    versions = {"jax": jax.__version__, "jaxlib": jaxlib.__version__}
    default_backend = jax.default_backend() if backend else None
    return {
        "cpu_model": model or platform.processor() or None,
        "cpu_id": cpu_id(),
        "machine": platform.machine(),
        "isa": None if flags is None else [f for f in ISA_FLAGS if f in have],
        "cpu_count": os.cpu_count(),
        "usable_cpus": usable_cpus(),
        **versions,
        "backend": default_backend,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "packages": {name: _version(name) for name in PACKAGES},
    }


def _flag_name(flag: str) -> str:
    return flag.split("=", 1)[0]


def pin_cpu_numerics(env=None) -> str:
    """Add :data:`PIN_FLAGS` to ``env["XLA_FLAGS"]`` (``env`` defaults to ``os.environ``) and
    return the new value.  Idempotent; flags already present are kept, and a flag the caller
    already set (e.g. ``--xla_cpu_max_isa=SSE4_2``) is left as the caller set it.

    Call it before the first jax computation: XLA parses ``XLA_FLAGS`` once, when the CPU
    backend initialises; later changes have no effect on this process.

    What it does: (1) caps the instructions XLA:CPU's LLVM code generator may emit at
    :data:`PINNED_ISA`, so the code it compiles (the whole MJX simulation, the PRNG, the
    elementwise and reduction loops) is what an AVX2+FMA host would get instead of the widest
    the host offers (AVX-512 here; measured: AVX2 and AVX-512 codegen give different MJX bits
    from the first training call on); (2) routes matrix products from YNNPACK (host-dispatched
    kernels, not capped by the ISA flag) to Eigen.  On one machine the result is then the same
    with 1 or 2 threads (measured).

    What it cannot guarantee: bit-identical results across machines.  That was not yet
    measured on two different CPUs (experiments/results/repro_cpu.md says what was); a CPU
    without AVX2/FMA gets other bits regardless; Eigen may still differ with the host in ways not
    tested; and jax/jaxlib/MuJoCo/flax/optax versions change the bits.  It also costs speed
    (repro_cpu.md).  Record :func:`fingerprint` with a result and compare hashes
    (``python -m experiments.repro_check``) before claiming two machines agree.  A misspelt ISA
    value is only warned about by XLA (``Unknown CPU ISA``) and otherwise ignored.
    """
    env = os.environ if env is None else env
    current = env.get("XLA_FLAGS", "").split()
    names = {_flag_name(f) for f in current}
    added = [f for f in PIN_FLAGS if _flag_name(f) not in names]
    value = " ".join(current + added)
    env["XLA_FLAGS"] = value
    return value
