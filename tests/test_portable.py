"""Results name files so another machine can use them (issue 27 item 6): paths relative to the
project, shipped assets by their package name, commands as ``python -m ...`` with portable
arguments; readers find a recorded name again from any working folder."""

import json
import re
import subprocess
from pathlib import Path

import numpy as np

from xuav_jax import files
from xuav_jax.flight.policy import default_policy, digest

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = "xuav_jax/assets/policies/suburban_sac.msgpack"
ABSOLUTE = re.compile(r"(?<![\w.~:/$%-])/(?:[\w.+-]+/)+[\w.+-]*")
"""a machine path: ``/a/b...`` not inside a word, URL or ``$VAR/...`` (``km/h``, ``1/2`` are not)"""


def test_portable_names(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "x").mkdir(parents=True)
    assert files.portable(default_policy()) == SHIPPED  # the package's, wherever the working folder is
    assert files.portable(tmp_path / "runs" / "x" / "policy.msgpack") == "runs/x/policy.msgpack"
    assert files.portable("runs/x/../x/policy.msgpack") == "runs/x/policy.msgpack"
    assert files.portable("../elsewhere/a.npz") == "../elsewhere/a.npz"
    assert files.portable("/nonexistent-root/a.npz") == "/nonexistent-root/a.npz"  # no portable name exists


def test_locate_finds_recorded_names_from_another_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shipped = default_policy()
    assert files.locate(SHIPPED) == shipped
    assert files.locate("assets/policies/suburban_sac.msgpack") == shipped  # records from before the move
    assert files.locate("/some/machine/xuav_jax/assets/policies/suburban_sac.msgpack") == shipped
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "p.msgpack").write_bytes(b"x")
    assert files.locate("runs/p.msgpack") == Path("runs/p.msgpack")
    assert files.locate("runs/missing.msgpack") == Path("runs/missing.msgpack")


def test_portable_command(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["--out", str(tmp_path / "runs" / "t"), f"--checkpoint={default_policy()}", "--note", "a b", "--seed", "3"]
    assert files.portable_command("xuav_jax.eval", argv) == (
        f"python -m xuav_jax.eval --out runs/t --checkpoint={SHIPPED} --note 'a b' --seed 3")


def test_a_recording_naming_its_policy_portably_is_found_elsewhere(tmp_path, monkeypatch):
    """explain/report find the policy a recording names by its portable name from any folder."""
    from xuav_jax.explain import sources
    from xuav_jax.flight import recording

    t, n = 6, 1
    rec = {"xy": np.zeros((t + 1, n, 2)), "yaw": np.zeros((t + 1, n)), "obs": np.zeros((t, n, 29)),
           "action": np.zeros((t, n, 2)), "goal": np.ones((n, 2)), "outcome": np.zeros(n), "length": np.full(n, t)}
    monkeypatch.chdir(tmp_path)
    recording.write(tmp_path / "episodes.npz", rec, scene="suburban", scene_seed=-1, seed=0, policy="sac",
                    checkpoint=SHIPPED, checkpoint_sha256=digest(default_policy()))
    got, _, chosen, reason = sources.find("suburban", str(tmp_path / "episodes.npz"))
    assert reason == "" and Path(chosen) == default_policy()


def test_policy_description_names_the_shipped_policy_by_its_package_name(tmp_path, monkeypatch):
    from xuav_jax.flight import policy

    monkeypatch.chdir(tmp_path)
    _, desc = policy.load("sac")
    assert desc["checkpoint"] == SHIPPED


def _result_files():
    out = subprocess.run(["git", "ls-files", "results", "experiments/results", "xuav_jax/assets"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout.split()
    return [f for f in out if f.endswith((".json", ".md", ".txt", ".csv"))]


def test_committed_results_hold_no_absolute_path():
    """Every committed record (json, md, txt, csv; the GPU logs under experiments/results/gpu_logs/*.log
    are verbatim transcripts and stay as printed) names files portably, and no record names the
    ``assets/policies/`` of before the package held them."""
    found = _result_files()
    assert len(found) > 50
    bad = {}
    for f in found:
        text = (ROOT / f).read_text()
        hits = ABSOLUTE.findall(text) + re.findall(r"(?<![\w/.-])assets/policies/\S*", text)
        if hits:
            bad[f] = sorted(set(hits))[:3]
    assert not bad, bad


MACHINE = re.compile(r"(?<![\w.$-])/(?:work|root|Users|private/var)/[\w.+-]+|(?<![\w.$-])/home/[\w.-]+/|/tmp/pytest-")
"""the roots of this or another machine's own folders (a checkout, a home, pytest's scratch)"""


def test_no_committed_file_names_a_machine_path():
    """No tracked text file (code, docs, records, GPU logs) names a folder of the machine it was
    written on; this file's own examples are the exception."""
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    bad = {}
    for f in files:
        if f == "tests/test_portable.py" or not (ROOT / f).is_file():
            continue
        try:
            text = (ROOT / f).read_text()
        except UnicodeDecodeError:
            continue  # a binary file (an image, a policy)
        hits = MACHINE.findall(text)
        if hits:
            bad[f] = sorted(set(hits))[:3]
    assert not bad, bad
    assert MACHINE.findall("a /work/main/runs/x b /root/out/y /home/me/z /tmp/pytest-of-root/1 $OUT/x /usr/bin/time")[:4] == [
        "/work/main", "/root/out", "/home/me/", "/tmp/pytest-"]


def test_the_absolute_path_pattern_catches_machine_paths():
    text = json.dumps({"a": "/work/main/runs/x", "b": "--out /tmp/x/y", "c": "10 km/h, 1/2, $OUT/x, https://a.b/c/d"})
    assert ABSOLUTE.findall(text) == ["/work/main/runs/x", "/tmp/x/y"]
