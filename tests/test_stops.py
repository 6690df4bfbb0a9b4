"""Stops and failures leave nothing behind (issue 27 items 2 and 3): SIGINT/SIGTERM at any moment
end in one line with exit status 130/143 within a second or two; a run that fails or is stopped
before its first training call ends leaves no run folder; no empty TensorBoard file; no
``MUJOCO_LOG.TXT`` in the working folder."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from xuav_jax import signals, train

REPO = Path(__file__).resolve().parent.parent
TOY = ["--env", "toy", "--train.num_envs", "8", "--train.iterations_per_call", "10", "--train.replay_capacity", "2000",
       "--train.learning_starts", "64", "--sac.batch_size", "32", "--sac.actor_hidden", "16", "16",
       "--sac.critic_hidden", "16", "16", "--train.total_env_steps", "160", "--train.eval_every_steps", "80",
       "--train.eval_during_episodes", "5", "--train.eval_episodes", "4"]


@pytest.fixture(scope="module")
def own_cache(tmp_path_factory):
    """A compilation cache of these runs only: none can find the first training call (each is
    stopped compiling it)."""
    return str(tmp_path_factory.mktemp("stops-cache"))


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT])  # Ctrl-C; the other three take the same path (one handler for
# signals.SIGNALS), and test_one_signal_gives_one_stop_line_at_any_moment sends each during a first compilation
def test_a_signal_during_the_first_compilation_stops_at_once(tmp_path, sig, own_cache):
    """The run folder has started (its step-0 checkpoint is written) and the first training call
    is compiling (tens of seconds for a scene): the signal ends the program within two seconds,
    in one line, with 128 + the signal's number, and the folder it made (and runs/) is gone."""
    name = "compiling"
    ckpt = tmp_path / "runs" / name / "checkpoint.msgpack"
    env = dict(os.environ, XUAV_JAX_CACHE_DIR=own_cache,
               PYTHONPATH=str(REPO))  # a real compilation of the first call: no other run's cache
    proc = subprocess.Popen(
        [sys.executable, "-m", "xuav_jax.train", "--scene", "suburban", "--name", name, "--train.num_envs", "4",
         "--train.iterations_per_call", "2", "--train.replay_capacity", "2000", "--sac.batch_size", "32",
         "--train.learning_starts", "8", "--train.eval_every_steps", "0"],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while not ckpt.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert ckpt.exists(), proc.communicate()
    time.sleep(0.5)  # inside the first call's compilation (a scene's takes >= 10 s on this CPU)
    sent = time.time()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    took = time.time() - sent
    assert proc.returncode == 128 + sig, err
    assert took < 2.0, f"{took:.1f} s to stop"
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and f"stopped by {sig.name}" in lines[0] and "removed runs" in lines[0], err
    assert not (tmp_path / "runs").exists(), "the run folder (and the runs folder it made) is removed"
    assert sorted(p.name for p in tmp_path.iterdir()) == [], "nothing else in the working folder (no MUJOCO_LOG.TXT)"


class _FailingFirstCall(Exception):
    pass


def test_a_failure_in_the_first_call_leaves_no_run_folder(tmp_path, monkeypatch):
    """An exception while the first training call runs (its compilation, say) removes the folder
    the run made; a run that ends normally holds no empty file (no 0-byte TensorBoard file)."""
    from xuav_jax.sac import loop

    real = loop.make_trainer

    def train_call(*_):
        raise _FailingFirstCall("compilation failed")

    def failing(*a, **k):
        return real(*a, **k)._replace(train_call=train_call)

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(loop, "make_trainer", failing)
    with pytest.raises(_FailingFirstCall):
        train.main([*TOY, "--runs-dir", "runs", "--name", "failed"])
    assert not (tmp_path / "runs").exists()
    monkeypatch.setattr(loop, "make_trainer", real)
    assert train.main([*TOY, "--runs-dir", "runs", "--name", "ok"]) == 0
    files = [p for p in (tmp_path / "runs" / "ok").rglob("*") if p.is_file()]
    assert any(p.name.startswith("events.out.tfevents") for p in files)
    assert not [p.name for p in files if p.stat().st_size == 0]


def test_a_failure_building_the_env_leaves_no_run_folder(tmp_path, monkeypatch):
    from xuav_jax.sac import loop

    def broken(*_):
        raise RuntimeError("env build failed")

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(loop, "make_environments", broken)
    with pytest.raises(RuntimeError, match="env build failed"):
        train.main([*TOY, "--name", "x"])
    assert list(tmp_path.iterdir()) == []


def test_a_signal_while_a_run_holds_progress_lets_the_call_finish(capfd):
    """In keep mode the watcher only says the call is being finished; the loop reads the signal."""
    previous = signal.getsignal(signal.SIGINT)
    with signals.Stopper() as stop:
        stop.keep("finishing the current training call, then saving a checkpoint")
        os.kill(os.getpid(), signal.SIGINT)
        deadline = time.time() + 5
        err = ""
        while (stop.signal is None or "SIGINT: finishing" not in err) and time.time() < deadline:
            time.sleep(0.01)
            err += capfd.readouterr().err  # the watcher's line, whenever its thread gets the core
        assert stop.signal == signal.SIGINT and signals.active() is stop
    assert signals.active() is None and signal.getsignal(signal.SIGINT) is previous
    assert "SIGINT: finishing the current training call" in err + capfd.readouterr().err


def test_mujoco_writes_no_log_file_into_the_working_folder(tmp_path, monkeypatch):
    from xuav_jax._quiet import mujoco

    monkeypatch.chdir(tmp_path)
    model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body></worldbody></mujoco>')
    data = mujoco.MjData(model)
    data.qpos[0] = np.nan
    mujoco.mj_step(model, data)  # MuJoCo warns: "Nan, Inf or huge value in QPOS"
    assert data.warning[mujoco.mjtWarning.mjWARN_BADQPOS].number == 1
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def _catches(pid: int, sig) -> bool:
    """Whether process ``pid`` has a handler for ``sig`` (Linux's SigCgt mask): before the interpreter
    has run the package's first lines no program can catch a signal, and the default action ends it
    silently, so start-up is timed from there."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return True  # gone: nothing to wait for
    mask = next((int(line.split()[1], 16) for line in status.splitlines() if line.startswith("SigCgt:")), 0)
    return bool(mask >> (int(sig) - 1) & 1)


def _stop_once(tmp_path, flags, index: int, sig, phase: str, delay: float):
    """Start a toy training ``r<index>``, send ``sig`` ``delay`` seconds into ``phase``; return (stderr, exit status)."""
    folder = tmp_path / f"r{index}"
    proc = subprocess.Popen([sys.executable, "-m", "xuav_jax.train", *flags, "--name", folder.name], cwd=tmp_path,
                            env=dict(os.environ, PYTHONPATH=str(REPO)), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready = {"start-up": lambda: _catches(proc.pid, sig),  # importing JAX, parsing, the env build
             "compilation": lambda: (folder / "checkpoint.msgpack").exists(),  # the step-0 checkpoint: the first call compiles
             "loop": lambda: (folder / "progress.csv").exists() and len((folder / "progress.csv").read_text().splitlines()) > 2}[phase]
    deadline = time.time() + 120
    while not ready() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return err, proc.returncode


@pytest.mark.slow
def test_one_signal_gives_one_stop_line_at_any_moment(tmp_path):
    """24 runs, each stopped once by one of the four signals at a random moment of start-up (timed
    from the moment the program catches the signal: see ``_catches``),
    of the env build and first compilation, or of the loop and its checkpoint writes (one after
    every call here): exactly one ``stopped by`` line, exit status 128 + the signal, and either no
    run folder (stopped before the first call ended) or one whose checkpoint reads whole and
    matches its last CSV row; the last such folder resumes."""
    from concurrent.futures import ThreadPoolExecutor

    from xuav_jax.sac import CheckpointError, read_checkpoint_meta

    rng = np.random.default_rng(43)
    flags = [*TOY, "--train.total_env_steps", "2000000", "--train.checkpoint_every_s", "0", "--train.eval_every_steps", "0",
             "--runs-dir", str(tmp_path)]
    cases = [(i, sig, phase, float(rng.uniform(0.0, {"start-up": 3.0, "compilation": 0.3, "loop": 1.0}[phase])))
             for i, (sig, phase) in enumerate((s, p) for p in ("start-up", "compilation", "loop")
                                              for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT) * 2)]
    with ThreadPoolExecutor(2) as pool:  # two at a time: the machine's two cores
        outcomes = list(pool.map(lambda c: _stop_once(tmp_path, flags, *c), cases))
    kept = []
    for (i, sig, phase, delay), (err, status) in zip(cases, outcomes):
        where = f"run {i}, {sig.name} {delay:.2f} s into {phase}: {err[-800:]}"
        lines = [line for line in err.splitlines() if "stopped by" in line]
        assert len(lines) == 1 and sig.name in lines[0], where
        assert status == 128 + sig, where
        folder = tmp_path / f"r{i}"
        if not folder.exists():
            continue
        try:
            meta = read_checkpoint_meta(folder / "checkpoint.msgpack")
        except CheckpointError as e:
            raise AssertionError(f"{where}: {e}") from None
        rows = list(csv.DictReader((folder / "progress.csv").open())) if (folder / "progress.csv").exists() else []
        assert (int(rows[-1]["env_steps"]) if rows else 0) == meta["env_steps"], where
        kept.append((folder, meta))
    assert len(kept) >= 8, "the loop's runs keep their folders"
    folder, meta = kept[-1]  # resumed for two more seconds of training (a budget change a resume may make)
    proc = subprocess.run([sys.executable, "-m", "xuav_jax.train", *flags, "--name", folder.name, "--resume",
                           "--train.time_budget_s", str(meta["wall_clock_s"] + 2.0)], cwd=tmp_path,
                          env=dict(os.environ, PYTHONPATH=str(REPO)), capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert read_checkpoint_meta(folder / "checkpoint.msgpack")["env_steps"] > meta["env_steps"]
