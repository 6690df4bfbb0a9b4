"""A run's logs: ``progress.csv`` (one row per seed per jitted call) and TensorBoard events
files, read back by a resume, which keeps what is damaged aside rather than drop it.

* :func:`read_progress`: the CSV's whole rows and its damaged lines (a field not its number, a
  wrong count of fields, bytes that are not text); an unfinished last line is a write a kill
  cut short, not damage;
* :class:`EventsFile`: an events file a run writes (TFRecord frames of ``Event`` protos, as
  TensorBoard reads them), made new with ``O_EXCL | O_NOFOLLOW``;
* :func:`truncate_events`: an events file cut back to a step, each frame's CRCs checked;
* :func:`keep_aside`: a damaged file, as it was, in ``<name>.damaged-<n>``.
"""

from __future__ import annotations

import csv
import os
import socket
import struct
import time
from pathlib import Path

from xuav_jax.files import atomic_write_bytes, open_regular, read_regular

CSV_FIELDS = (
    "seed", "iteration", "env_steps", "updates", "wall_clock_s", "steps_per_s", "episodes", "success_rate",
    "crash_rate", "out_of_bounds_rate", "time_limit_rate", "mean_return", "mean_length", "alpha",
    "critic_loss", "actor_loss", "alpha_loss", "entropy", "q_mean", "replay_size",
)  # fmt: skip
EVENTS_FLUSH_S = 30.0
"""the longest the TensorBoard events of a run wait in memory before they are written"""


def keep_aside(path: Path, data: bytes, within: Path) -> Path:
    """Write ``data`` (a damaged file's bytes, as found) to ``<path>.damaged-<n>`` (the first
    free ``n``) and return that path.  An events file's copy is named ``tf-events``, not
    ``tfevents``: TensorBoard reads every file whose name holds ``tfevents``."""
    base = path.name.replace("tfevents", "tf-events")
    n = 1
    while os.path.lexists(path.with_name(f"{base}.damaged-{n}")):
        n += 1
    aside = path.with_name(f"{base}.damaged-{n}")
    atomic_write_bytes(aside, data, within=within)
    return aside


def read_progress(path: Path) -> tuple[list[dict], list[int] | None]:
    """``(rows, damaged)``: the whole rows of the ``progress.csv`` ``path`` and the numbers of
    its damaged lines (a field that does not read as its number, a wrong count of fields, bytes
    that are not text; None when the header is not this version's, which makes every row
    unreadable).  An unfinished last line that starts like a row is a write a kill cut short,
    past the checkpoint: neither a row nor damage.  No file, or an empty one: no rows."""
    data = read_regular(path) if os.path.lexists(path) else b""
    if not data:
        return [], []
    lines = data.split(b"\n")
    if _csv_values(lines[0]) != list(CSV_FIELDS):
        return [], None
    rows, damaged = [], []
    for number, line in enumerate(lines[1:], start=2):
        last = number == len(lines)
        if not line.strip(b"\r"):
            continue  # an empty line (the end of the file): nothing to read
        values = _csv_values(line)
        if values is not None and len(values) == len(CSV_FIELDS) and _numbers(values, len(values)):
            rows.append(dict(zip(CSV_FIELDS, values)))
        elif not (last and values is not None and _cut_row(values)):
            damaged.append(number)
    return rows, damaged


def _cut_row(values: list[str]) -> bool:
    """Whether ``values`` is the start of a row (a write cut short): whole numbers, then the start of one."""
    return (len(values) <= len(CSV_FIELDS) and _numbers(values, len(values) - 1)
            and set(values[-1]) <= set("0123456789+-.eEinfa"))


_INTEGER_FIELDS = {"seed", "iteration", "env_steps", "updates", "episodes", "replay_size"}


def _csv_values(line: bytes) -> list[str] | None:
    """The fields of one CSV line, or None when it is not text a CSV reader reads."""
    try:
        return next(csv.reader([line.decode().rstrip("\r")]), [])
    except (UnicodeDecodeError, csv.Error):
        return None


def _numbers(values: list[str], count: int) -> bool:
    """Whether the first ``count`` of a row's ``values`` read as their field's number."""
    try:
        for name, value in zip(CSV_FIELDS[:count], values[:count]):
            int(value) if name in _INTEGER_FIELDS else float(value)
    except ValueError:
        return False
    return True


def _masked_crc(data: bytes) -> int:
    from tensorboardX.record_writer import masked_crc32c

    return masked_crc32c(data)


def events_frame(event) -> bytes:
    """One TFRecord frame of the ``Event`` proto ``event``: its length, the length's masked
    CRC-32C, the proto, the proto's masked CRC-32C."""
    data = event.SerializeToString()
    header = struct.pack("<Q", len(data))
    return header + struct.pack("<I", _masked_crc(header)) + data + struct.pack("<I", _masked_crc(data))


class EventsFile:
    """A TensorBoard events file this run writes, ``events.out.tfevents.<time>.<host>.<pid>[.<n>]``:
    made new (``O_EXCL | O_NOFOLLOW``: never a file that was there, never through a link), one
    frame (:func:`events_frame`) per scalar, written at :meth:`flush` or every
    :data:`EVENTS_FLUSH_S`.  ``purge_step``: the step from which TensorBoard drops the points
    of the run's earlier files (a ``SessionLog.START`` event, as ``tensorboardX.SummaryWriter`` writes)."""

    def __init__(self, folder: Path, purge_step: int | None = None):
        from tensorboardX.proto.event_pb2 import Event, SessionLog

        now = time.time()
        name = f"events.out.tfevents.{int(now):010d}.{socket.gethostname()}.{os.getpid()}"
        for n in range(100):  # a run of this process began in this second: the next free name
            self.path = Path(folder) / (f"{name}.{n}" if n else name)
            if not os.path.lexists(self.path) or os.path.islink(self.path):
                break
        self._file = os.fdopen(open_regular(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL), "wb")
        self._flushed = time.monotonic()
        self._file.write(events_frame(Event(wall_time=now, step=purge_step or 0, file_version="brain.Event:2")))
        if purge_step is not None:
            self._file.write(events_frame(Event(wall_time=now, step=purge_step, session_log=SessionLog(status=SessionLog.START))))

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        from tensorboardX.proto.event_pb2 import Event
        from tensorboardX.proto.summary_pb2 import Summary

        self._file.write(events_frame(Event(wall_time=time.time(), step=int(step),
                                            summary=Summary(value=[Summary.Value(tag=tag, simple_value=float(value))]))))
        if time.monotonic() - self._flushed >= EVENTS_FLUSH_S:
            self.flush()

    def flush(self) -> None:
        self._file.flush()
        self._flushed = time.monotonic()

    def close(self) -> None:
        self._file.close()


def truncate_events(path: Path, below_step: int, within=None) -> tuple[int, Path | None]:
    """Rewrite the TensorBoard events file ``path`` without the events at ``step >= below_step``
    (what a killed run wrote after the checkpoint a resume starts from); returns how many went
    and where a damaged file was kept (:func:`keep_aside`), or None.  Records are TFRecord frames
    (:func:`events_frame`), copied whole, their CRCs with them.  A frame cut short at the end is a
    write a kill interrupted and goes; one whose length or bytes do not match their CRC, or a file
    without one whole frame, is damage: the file as it was is kept aside, the whole frames before
    it stay.  A file left with no frame goes rather than stay empty.  ``within``: as
    ``files.atomic_write_bytes``."""
    from google.protobuf.message import DecodeError
    from tensorboardX.proto.event_pb2 import Event

    data = read_regular(path)
    kept, dropped, i, damaged = bytearray(), 0, 0, False
    while i < len(data):
        if i + 12 > len(data):
            break  # a header cut by a kill
        header, (crc,) = data[i:i + 8], struct.unpack("<I", data[i + 8:i + 12])
        if _masked_crc(header) != crc:
            damaged = True
            break
        (n,) = struct.unpack("<Q", header)
        frame = data[i:i + 12 + n + 4]
        if len(frame) < 12 + n + 4:
            break  # a record cut by a kill: dropped with what follows
        body, (crc,) = frame[12:12 + n], struct.unpack("<I", frame[12 + n:])
        try:
            event = Event.FromString(body) if _masked_crc(body) == crc else None
        except DecodeError:
            event = None
        if event is None:
            damaged = True
            break
        if event.step >= below_step and not event.HasField("file_version"):
            dropped += 1
        else:
            kept += frame
        i += 12 + n + 4
    damaged = damaged or (i == 0 and bool(data))  # not one whole frame: no kill leaves that (the first is whole)
    aside = keep_aside(path, data, Path(within) if within is not None else path.parent) if damaged else None
    if not kept:
        path.unlink()  # nothing whole to keep (what was there is aside): no empty file
    elif dropped or i != len(data):
        atomic_write_bytes(path, bytes(kept), within=within)
    return dropped, aside
