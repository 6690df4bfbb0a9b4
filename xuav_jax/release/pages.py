"""Pages' figures made from the result files, so a page and its files cannot disagree.

``python -m xuav_jax.release pages`` rewrites each block between ``<!-- NAME -->`` and
``<!-- /NAME -->`` of the pages in :data:`BLOCKS` from its file; a test checks that the committed
pages hold what the committed files give.
"""

from __future__ import annotations

import json
import re
import statistics
from pathlib import Path

from xuav_jax.scenes.splits import PAPER


def _pct(x: float, digits: int = 0) -> str:
    return f"{100 * x:.{digits}f}%"


def seeds_block(result: dict) -> str:
    """The eight-seed table of ``release runs`` (``results/make_train_seeds.json``): min / median
    per Table I row and pooled per scene, how many seeds meet the paper, the machine it ran on."""
    rows, pooled = result["summary"], {p["scene"]: p for p in result.get("pooled", [])}
    label = lambda r: r["scene"] + (" committed" if r["scene_seed"] is None else f" {r['scene_seed']}")  # noqa: E731
    machine = result.get("machine") or {}
    n = len(result["seeds"])
    lines = [f"| over {n} seeds | " + " | ".join(label(r) for r in rows) + " | suburban pooled | urban pooled |",
             "|---" * (len(rows) + 3) + "|"]
    for key, digits in (("min", 0), ("median", 1)):
        lines.append(f"| {key} | " + " | ".join(_pct(r[key], digits) for r in rows) + " | "
                     + " | ".join(_pct(pooled[s][key], 2) if s in pooled else "-" for s in ("suburban", "urban")) + " |")
    lines.append("| seeds meeting the bar | " + " | ".join(f"{r['seeds_meeting_paper']}/{r['seeds']}" for r in rows) + " | "
                 + " | ".join(f"{pooled[s]['seeds_meeting_bar']}/{n}" if s in pooled else "-" for s in ("suburban", "urban")) + " |")
    steps = sorted({s["policy_env_steps"] for s in result["seeds"]})
    lines += ["", f"Bars: the paper per row ({_pct(PAPER['suburban'])} suburban, {_pct(PAPER['urban'])} urban); "
              + (f"pooled over a seed's {pooled['suburban']['per_seed'][0]['episodes']} episodes per scene "
                 f"{_pct(pooled['suburban']['bar'])} suburban, {_pct(pooled['urban']['bar'])} urban. " if pooled else "")
              + f"{result['episodes']} episodes per row; the policies shipped from env steps "
              + ", ".join(f"{s:,}" for s in steps) + f"; trained on {machine.get('cpu_model', '?')} "
              f"({machine.get('cpu_id') or 'CPU id not recorded'}), flags `{machine.get('xla_flags', '')}`."]
    return "\n".join(lines)


def table_block(result: dict) -> str:
    """``release table``'s Table I (``results/table.json``): the policy's success per row, its
    failures by kind over each scene's rows, and the fly-straight baseline's range."""
    rows = result["rows"]
    sac = [r for r in rows if r["policy"] == "sac"]
    lines = ["| scene | committed | seed 1 | seed 2 | seed 3 | crashes / out of bounds / time limits | fly straight at the goal |",
             "|---|---|---|---|---|---|---|"]
    for scene in ("suburban", "urban"):
        mine = [r for r in sac if r["scene"] == scene]
        straight = [r["success_rate"] for r in rows if r["policy"] == "straight" and r["scene"] == scene]
        fails = [sum(r["counts"][k] for r in mine) for k in ("crash", "out_of_bounds", "time_limit")]
        lines.append(f"| {scene} | " + " | ".join(f"**{_pct(r['success_rate'])}**" for r in mine)
                     + f" | {' / '.join(map(str, fails))} in {sum(r['episodes'] for r in mine)} | "
                     + (f"{_pct(min(straight))}-{_pct(max(straight))}" if straight else "-") + " |")
    sha = {r.get("checkpoint_sha256", "")[:8] for r in sac}
    lines += ["", f"Policy sha256 {', '.join(sorted(sha))}...; `{result['command']}`."]
    return "\n".join(lines)


def pick_block(result: dict) -> str:
    """``experiments.checkpoint_validation``'s judgement of the in-run pick: per run the shipped and
    the best checkpoint off-line, the gap, and each selection rule over the same flights."""
    lines = ["| seed run | shipped | its validation (sub / urban) | best checkpoint | best's | shipped - best |",
             "|---|---|---|---|---|---|"]
    for r in result["runs"]:
        shipped = next(c for c in r["checkpoints"] if c["env_steps"] == r["shipped_env_steps"])
        lines.append(f"| `{r['run']}` | {r['shipped_env_steps'] // 1000}k | {_pct(shipped['suburban'], 1)} / {_pct(shipped['urban'], 1)} "
                     f"| {r['best_env_steps'] // 1000}k | {_pct(r['best_pooled'], 2)} | {r['shipped_minus_best_points']:+.2f} points |")
    lines += ["", "| rule, over the same flights | pooled min | pooled median | runs within one point of their best |", "|---|---|---|---|"]
    for name, row in {"shipped (the recipe's rule, as trained)": result["shipped"], **result["rules"]}.items():
        lines.append(f"| {name} | {_pct(row['pooled_min'], 2)} | {_pct(row['pooled_median'], 2)} | "
                     f"{row['within_one_point']}/{len(result['runs'])} |")
    return "\n".join(lines)


def candidates_block(results: dict) -> str:
    """Recipe candidates compared over seeds on validation layouts (``experiments.checkpoint_validation
    --shipped-only``, one file per candidate): each seed run's pooled rate of its shipped policy over
    the seed runs every candidate has, their min and median (the highest min is chosen), and the min
    over all of a candidate's seed runs where it has more."""
    rates = {name: {Path(run["run"]).name: run["shipped_pooled"] for run in r["runs"]} for name, r in results.items()}
    common = [seed for seed in next(iter(rates.values())) if all(seed in v for v in rates.values())]
    summary = {name: (min(v[s] for s in common), statistics.median(v[s] for s in common)) for name, v in rates.items()}
    best = max(summary, key=lambda name: summary[name][0])
    lines = ["| candidate | " + " | ".join(f"`{s}`" for s in common) + " | min | median | min over all its seed runs |",
             "|---" * (len(common) + 4) + "|"]
    for name, v in rates.items():
        label = f"**{name}** ({results[name]['candidate']}; chosen)" if name == best else f"{name} ({results[name]['candidate']})"
        more = f"{100 * min(v.values()):.2f} ({len(v)} runs)" if len(v) > len(common) else "-"
        lines.append(f"| {label} | " + " | ".join(f"{100 * v[s]:.2f}" for s in common)
                     + f" | {100 * summary[name][0]:.2f} | {100 * summary[name][1]:.2f} | {more} |")
    return "\n".join(lines)


BLOCKS = {("README.md", "seeds"): ("results/make_train_seeds.json", seeds_block),
          ("README.md", "table"): ("results/table.json", table_block),
          ("docs/recipe.md", "pick"): ("experiments/results/checkpoint_validation.json", pick_block),
          ("docs/recipe.md", "candidates"): ("experiments/results/recipe_candidates_*.json", candidates_block)}
"""(page, block name) -> (the result file it is made from, and the function); paths from the repository root.
A path with ``*`` gives the function every matching file, ``{the part * stood for: its contents}``, in name order."""


def _load(root: Path, path: str):
    if "*" not in path:
        return json.loads((root / path).read_text())
    head, tail = path.split("*")
    return {str(f.relative_to(root))[len(head):-len(tail) or None]: json.loads(f.read_text()) for f in sorted(root.glob(path))}


def render(page: str, text: str, root: Path) -> str:
    """``text`` (the page ``page``) with each of its :data:`BLOCKS` made again from its file under ``root``."""
    for (where, name), (path, make) in BLOCKS.items():
        if where != page:
            continue
        body = make(_load(root, path))
        pattern = re.compile(rf"(<!-- {name} -->\n).*?(<!-- /{name} -->)", re.S)
        if not pattern.search(text):
            raise ValueError(f"{page} has no <!-- {name} --> ... <!-- /{name} --> block")
        text = pattern.sub(lambda m: m.group(1) + body + "\n" + m.group(2), text)
    return text
