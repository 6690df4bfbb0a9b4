"""docs/api.md runs: every ```python block of it, in order, in one namespace, in a temporary folder."""

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_the_page_has_every_step():
    text = "\n".join(blocks())
    for call in ("make_env(", ".reset", ".step", "policy.load(", "act(", "explain_window(", "export("):
        assert call in text, call


@pytest.mark.slow
@pytest.mark.end_to_end  # builds the env, flies the shipped policy, explains and exports in-process
def test_every_snippet_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for i, code in enumerate(blocks()):
        exec(compile(code, f"{DOC.name} block {i + 1}", "exec"), namespace)  # noqa: S102
    out = capsys.readouterr().out
    assert "('Depth_11', 'Depth_12', 'Depth_13') (29,)" in out and "(16, 29)" in out
    assert "Velocity Action :" in out and "Yaw Rate Action :" in out and out.rstrip().endswith("True")
    assert (tmp_path / "policy.onnx").stat().st_size > 1000
