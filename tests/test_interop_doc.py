"""docs/interop.md's Python blocks stand alone: each parses and uses only names it imports or
binds before their use (the SB3 block once ended in ``obs``, which it never defined).  The SB3
and skrl blocks need packages the project does not install: where they are installed, each runs
as written with only its step count made small; elsewhere that test skips."""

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
    assert "pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu" in DOC.read_text()


TINY = {"stable_baselines3": ("total_timesteps=20_000", "total_timesteps=1_100"),  # 100 updates after learning_starts
        "skrl": ("num_envs, steps = 8, 20_000", "num_envs, steps = 8, 1_200")}   # 25 updates after learning_starts


@pytest.mark.slow
@pytest.mark.end_to_end  # each block builds the env and trains in-process
@pytest.mark.parametrize("package", list(TINY))
def test_the_trainer_block_runs_as_written_at_a_tiny_size(package):
    """The SB3 and skrl blocks, executed with only their step count made small (skipped where the
    trainer is not installed, as on the project's machines)."""
    pytest.importorskip(package)
    pytest.importorskip("torch")
    block = next(b for b in blocks() if f"from {package}" in b)
    old, new = TINY[package]
    assert block.count(old) == 1, f"the {package} block no longer says {old!r}"
    namespace = {}
    exec(compile(block.replace(old, new), f"docs/interop.md ({package} block)", "exec"), namespace)
    if package == "stable_baselines3":
        assert namespace["model"].num_timesteps == 1_100 and namespace["env"].action_space.contains(namespace["action"])
    else:
        assert len(namespace["agent"].memory) == 1_200  # every env step stored (the memory holds the run)


@pytest.mark.slow
@pytest.mark.end_to_end  # it reads the page's table through experiments.interop_trainers (out of the fast set)
def test_the_pages_trainer_figures_are_the_result_files():
    """The page's table of SB3 and skrl runs is ``experiments.interop_trainers``' table of its JSON, as written."""
    import json

    from experiments import interop_trainers

    result = json.loads((DOC.parents[1] / "experiments" / "results" / "interop_trainers.json").read_text())
    assert not result["smoke"] and all(result["results"][t]["complete"] for t in interop_trainers.TRAINERS)
    assert interop_trainers.markdown(result) in DOC.read_text()
    rows = {r["label"]: r for r in json.loads((DOC.parents[1] / "results" / "table.json").read_text())["rows"]}
    text = " ".join(DOC.read_text().split())
    assert result["straight_baseline"]["success_rate"] == rows["suburban straight"]["success_rate"]
    assert (f"Flying straight at the goal succeeds in {100 * rows['suburban straight']['success_rate']:.0f}% of those 100 "
            f"episodes (`results/table.json`, row \"suburban straight\"); the shipped policy in "
            f"{100 * rows['suburban']['success_rate']:.0f}%") in text


def test_the_pages_brax_figures_are_the_result_file():
    import json

    result = json.loads((DOC.parents[1] / "experiments" / "results" / "brax_ppo_cpu_600s.json").read_text())
    ppo, text = result["results"]["brax_ppo"], " ".join(DOC.read_text().split())
    assert (f"{ppo['env_steps']:,} env steps in {ppo['wall_clock_s']:.0f} s, first reached 90% on Brax's own evaluation "
            f"at {ppo['first_90pct_s']:.0f} s, and its final policy succeeded in "
            f"{round(100 * ppo['final_committed_success_rate'])} of the committed suburban scene's 100 episodes") in text
