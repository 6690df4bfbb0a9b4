"""The README's figures made from the result files, so the page and the files cannot disagree.

``python -m xuav_jax.release readme`` rewrites each block of ``README.md`` between
``<!-- NAME -->`` and ``<!-- /NAME -->`` from its file (:data:`BLOCKS`); a test checks that the
committed README holds what the committed files give.
"""

from __future__ import annotations

import json
import re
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


BLOCKS = {"seeds": ("results/make_train_seeds.json", seeds_block)}
"""README block name -> (the result file it is made from, relative to the repository, and the function)"""


def render(readme: str, root: Path) -> str:
    """``readme`` with every :data:`BLOCKS` block made again from its file under ``root``."""
    for name, (path, make) in BLOCKS.items():
        body = make(json.loads((root / path).read_text()))
        pattern = re.compile(rf"(<!-- {name} -->\n).*?(\n<!-- /{name} -->)", re.S)
        if not pattern.search(readme):
            raise ValueError(f"README has no <!-- {name} --> ... <!-- /{name} --> block")
        readme = pattern.sub(lambda m: m.group(1) + body + m.group(2), readme)
    return readme
