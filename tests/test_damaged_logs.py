"""Damaged logs are kept aside and told, never dropped in silence: a ``progress.csv`` row or
header, an events file of garbage or with a flipped byte; a write a kill cut short is no damage."""

import os
import shutil
import struct
from pathlib import Path

import pytest

from xuav_jax import train
from xuav_jax.sac import run_logs


def _events_file(path: Path, steps) -> None:
    from tensorboardX.proto.event_pb2 import Event
    from tensorboardX.proto.summary_pb2 import Summary

    frames = [run_logs.events_frame(Event(step=0, file_version="brain.Event:2"))]
    frames += [run_logs.events_frame(Event(step=s, summary=Summary(value=[Summary.Value(tag="x", simple_value=s)])))
               for s in steps]
    path.write_bytes(b"".join(frames))


def test_a_garbage_events_file_is_kept_aside_not_left_empty(tmp_path):
    path = tmp_path / "events.out.tfevents.1.host"
    garbage = bytes(range(256)) * 8
    path.write_bytes(garbage)
    dropped, aside = run_logs.truncate_events(path, 100, within=tmp_path)
    assert not path.exists() and aside == tmp_path / "events.out.tf-events.1.host.damaged-1"
    assert aside.read_bytes() == garbage and "tfevents" not in aside.name  # TensorBoard leaves it alone


def test_an_events_file_damaged_in_the_middle_keeps_its_whole_records(tmp_path):
    path = tmp_path / "events.out.tfevents.1.host"
    _events_file(path, [10, 20, 30, 40])
    original = path.read_bytes()
    data = bytearray(original)
    data[len(data) * 3 // 4] ^= 0x20  # in the third or fourth record
    path.write_bytes(bytes(data))
    dropped, aside = run_logs.truncate_events(path, 100, within=tmp_path)
    assert aside is not None and aside.read_bytes() == bytes(data)
    kept = path.read_bytes()
    assert 0 < len(kept) < len(data) and original.startswith(kept)
    assert run_logs.truncate_events(path, 100, within=tmp_path) == (0, None), "whole now: nothing more to say"


def test_an_events_record_cut_at_the_end_is_a_kill_not_damage(tmp_path):
    path = tmp_path / "events.out.tfevents.1.host"
    _events_file(path, [10, 20, 30])
    whole = path.read_bytes()
    path.write_bytes(whole[:-7])
    assert run_logs.truncate_events(path, 100, within=tmp_path) == (0, None)
    assert whole.startswith(path.read_bytes()) and not list(tmp_path.glob("*damaged*"))
    (n,) = struct.unpack("<Q", path.read_bytes()[:8])
    assert n > 0


TOY = ["--env", "toy", "--train.num_envs", "8", "--train.iterations_per_call", "10", "--train.replay_capacity", "2000",
       "--train.learning_starts", "64", "--sac.batch_size", "32", "--sac.actor_hidden", "16", "16", "--sac.critic_hidden", "16", "16",
       "--train.eval_episodes", "0", "--train.eval_every_steps", "0", "--train.time_budget_s", "0",
       "--train.checkpoint_every_s", "0"]


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory) -> Path:
    """A finished toy run of 6 calls (6 rows in progress.csv)."""
    runs = tmp_path_factory.mktemp("runs")
    assert train.main([*TOY, "--runs-dir", str(runs), "--name", "base", "--train.total_env_steps", "480"]) == 0
    return runs / "base"


def _resume(run: Path, capsys) -> list[str]:
    """Resume the finished run (it reads its logs back, trains nothing more and ships again); its stderr lines."""
    assert train.main([*TOY, "--runs-dir", str(run.parent), "--name", run.name, "--train.total_env_steps", "480",
                       "--resume"]) == 0
    return capsys.readouterr().err.strip().splitlines()


def _steps(run: Path) -> list[int]:
    return [int(line.split(b",")[2]) for line in (run / "progress.csv").read_bytes().splitlines()[1:]]


def test_a_bad_field_costs_its_row_alone_kept_aside_and_told(toy_run, tmp_path, capsys):
    """One bad field in row 3 of 6: the resume keeps the 5 others, the file as it was is kept
    aside, one line says so; the next resume has nothing to say."""
    run = tmp_path / "runs" / "run"
    shutil.copytree(toy_run, run)
    lines = (run / "progress.csv").read_bytes().split(b"\n")
    fields = lines[3].split(b",")
    fields[8] = b"0.5garbage"  # crash_rate
    lines[3] = b",".join(fields)
    damaged = b"\n".join(lines)
    (run / "progress.csv").write_bytes(damaged)
    err = _resume(run, capsys)
    assert len(err) == 1 and "1 damaged row (line 4)" in err[0] and "progress.csv.damaged-1" in err[0], err
    assert err[0].startswith("warning: ") and "its 5 whole rows" in err[0]
    assert (run / "progress.csv.damaged-1").read_bytes() == damaged
    assert _steps(run) == [80, 160, 320, 400, 480]
    assert _resume(run, capsys) == []
    assert _steps(run) == [80, 160, 320, 400, 480] and sorted(p.name for p in run.glob("*damaged*")) == ["progress.csv.damaged-1"]


def test_a_damaged_header_and_a_garbage_events_file_are_each_kept_aside_in_one_line(toy_run, tmp_path, capsys):
    run = tmp_path / "runs" / "run"
    shutil.copytree(toy_run, run)
    old_log = b"\x89PNG\r\n\x1a\n not a log"
    (run / "progress.csv").write_bytes(old_log)
    (events,) = run.glob("events.out.tfevents.*")
    garbage = os.urandom(4096)
    events.write_bytes(garbage)
    err = _resume(run, capsys)
    assert len(err) == 2, err
    assert any("progress.csv's header is not this version's" in line and "progress.csv.damaged-1" in line for line in err), err
    assert any(f"{events} is damaged" in line and "no record of it was whole" in line for line in err), err
    assert (run / "progress.csv.damaged-1").read_bytes() == old_log
    (aside,) = run.glob("events.out.tf-events.*.damaged-1")
    assert aside.read_bytes() == garbage and not events.exists()
    assert _steps(run) == [], "the log starts again at the checkpoint"
