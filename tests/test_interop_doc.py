"""docs/interop.md's Python blocks stand alone: each parses and uses only names it imports or
binds before their use (the SB3 block once ended in ``obs``, which it never defined).  The SB3
and skrl blocks need packages the project does not install, so none is run here."""

import ast
import builtins
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "interop.md"


def blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def _bound(node: ast.AST) -> set[str]:
    """Names a statement binds anywhere inside it (imports, assignments, loop and ``with`` targets, defs)."""
    out = set()
    for n in ast.walk(node):
        if isinstance(n, (ast.Import, ast.ImportFrom)):
            out |= {(a.asname or a.name).split(".")[0] for a in n.names}
        elif isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store):
            out.add(n.id)
        elif isinstance(n, (ast.FunctionDef, ast.ClassDef)):
            out.add(n.name)
        elif isinstance(n, ast.arg):
            out.add(n.arg)
    return out


def undefined(code: str) -> list[str]:
    """Names a top-level statement of ``code`` reads that no earlier statement (nor itself) binds."""
    known, missing = set(dir(builtins)), []
    for statement in ast.parse(code).body:
        here = _bound(statement)
        read = {n.id for n in ast.walk(statement) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
        missing += sorted(read - known - here)
        known |= here
    return missing


def test_the_checker_finds_an_undefined_name():
    assert undefined("from x import SAC\nmodel = SAC()\naction = model.predict(obs)\n") == ["obs"]
    assert undefined("import numpy as np\nfor k in range(2):\n    y = np.zeros(k)\nprint(y)\n") == []


@pytest.mark.parametrize("index", range(len(blocks())))
def test_each_block_stands_alone(index):
    code = blocks()[index]
    assert not undefined(code), (index, code.splitlines()[0])


def test_the_trainer_blocks_are_the_page_promises():
    text = "\n".join(blocks())
    sb3 = next(b for b in blocks() if "stable_baselines3" in b)
    assert "torch.set_num_threads(1)" in sb3 and "make_vec" not in sb3
    skrl = next(b for b in blocks() if "skrl" in b)
    assert "skrl_time_limits(SAC(" in skrl and 'autoreset_mode="SameStep"' in skrl
    assert "max_episode_steps=300" in text
    assert "pip install torch --index-url https://download.pytorch.org/whl/cpu" in DOC.read_text()
