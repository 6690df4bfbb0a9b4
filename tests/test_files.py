"""The one writer: figures and images are whole files or none, with the usual mode."""

import os
import stat

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

from xuav_jax.files import save_figure, save_image  # noqa: E402


def test_a_figure_is_written_whole_with_the_usual_mode(tmp_path):
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    save_figure(fig, tmp_path / "f.png", dpi=50)
    plt.close(fig)
    data = (tmp_path / "f.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 500
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE((tmp_path / "f.png").stat().st_mode) == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]  # no temporary file left


def test_a_failing_figure_leaves_the_previous_file(tmp_path):
    (tmp_path / "f.png").write_bytes(b"previous")
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    with pytest.raises(ValueError):
        save_figure(fig, tmp_path / "f.png", dpi=-1)  # matplotlib refuses before a byte is written
    plt.close(fig)
    assert (tmp_path / "f.png").read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]


def test_an_image_is_written_whole(tmp_path):
    save_image(Image.fromarray(np.zeros((4, 6, 3), np.uint8)), tmp_path / "i.png")
    assert Image.open(tmp_path / "i.png").size == (6, 4)


def test_a_resume_drops_the_abandoned_tensorboard_points(tmp_path):
    """``truncate_events``: the events at or past the resumed step go from the file itself."""
    import struct

    from tensorboardX import SummaryWriter
    from tensorboardX.proto.event_pb2 import Event

    from xuav_jax.sac.run_folder import truncate_events

    w = SummaryWriter(str(tmp_path))
    for step in (10, 20, 30, 40):
        w.add_scalar("x", float(step), step)
    w.close()
    (events,) = tmp_path.glob("events.out.tfevents.*")
    assert truncate_events(events, 25) == (2, None)

    def steps(data):
        out, i = [], 0
        while i < len(data):
            (n,) = struct.unpack("<Q", data[i:i + 8])
            e = Event.FromString(data[i + 12:i + 12 + n])
            out += [e.step] if e.summary.value else []
            i += 16 + n
        return out

    assert steps(events.read_bytes()) == [10, 20]
    assert truncate_events(events, 25) == (0, None)
