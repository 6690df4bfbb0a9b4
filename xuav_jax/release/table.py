"""``release table``: Table I of a policy on every row, the table of record.

:func:`table_rows` flies a policy (default: the shipped one) and the fly-straight baseline on
the committed scenes and the unseen layouts 1-3 of both kinds (:data:`xuav_jax.scenes.splits.TABLE_ROWS`),
each row with the episodes of ``python -m xuav_jax.eval``; :func:`write_table` checks every
output first, then writes ``table.json`` and ``table.md`` (the paper's layout) and the
committed scenes' top views, and, for the shipped policy's own table, records every row's
success rate in its card.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Callable

from xuav_jax.errors import UsageError
from xuav_jax.files import atomic_write_bytes, remove_stale_temps, writable_file, writable_folder
from xuav_jax.flight.policy import default_policy
from xuav_jax.flight.table import evaluate, format_table
from xuav_jax.scenes.splits import UNSEEN_LAYOUTS
from xuav_jax.sim.env import EnvConfig

SCENES = ("suburban", "urban")


def table_rows(checkpoint: str | None = None, episodes: int = 100, seed: int = 0, scene_seeds=UNSEEN_LAYOUTS,
               straight: bool = True, out_dir: Path | None = None, quiet: bool = True,
               log: Callable[[str], None] | None = None, env: EnvConfig | None = None) -> list[dict]:
    """Table I rows: per scene kind, the committed scene then ``scene_seeds``; the SAC policy and,
    with ``straight``, the baseline.  Recordings and top views go under ``out_dir`` (default runs/table).
    ``env``: the ``EnvConfig`` every row flies, its scene and layout set by the row (default: the
    defaults); ``log`` hears each row's line of the table."""
    out_dir = Path(out_dir or "runs/table")
    env = env or EnvConfig()
    rows = []
    for scene in SCENES:
        for scene_seed in (None, *scene_seeds):
            config = dataclasses.replace(env, scene=scene, scene_seed=scene_seed)
            for policy in ("sac", "straight") if straight else ("sac",):
                t0 = time.perf_counter()
                folder = out_dir / f"{scene}_{'committed' if scene_seed is None else scene_seed}"
                row = evaluate(config, episodes, seed, policy, checkpoint, folder, quiet=quiet, plot=scene_seed is None)
                row["wall_s_including_env_build_and_compile"] = round(time.perf_counter() - t0, 1)
                rows.append(row)
                if log is not None:
                    log(format_table([row]).splitlines()[-1])
    return rows


def _tag_ok(tag: str) -> bool:
    return all(c.isalnum() or c in "-_." for c in tag) and not tag.startswith(".")


def write_table(checkpoint: str | None, episodes: int, seed: int, out: Path, tag: str, straight: bool, env: EnvConfig,
                command: str, record: bool, log: Callable[[str], None] | None = None) -> list[dict]:
    """Fly :func:`table_rows` and write ``out/table[_<tag>].json`` / ``.md`` and the committed
    scenes' top views (recordings under ``runs/table[_<tag>]/``); with ``record``, the shipped
    policy's card records every SAC row's success rate and ``command``.  Every output is checked
    before the first flight (``UsageError``) and made once the rows are in; the rows."""
    if checkpoint and not Path(checkpoint).is_file():
        raise UsageError(f"checkpoint {checkpoint} does not exist")
    if tag and not _tag_ok(tag):
        raise UsageError(f"--tag must be letters, digits, '-', '_' or '.' (not first), got {tag!r}")
    suffix = f"_{tag}" if tag else ""
    writable_folder(out)
    runs = writable_folder(Path("runs") / f"table{suffix}")
    card_path = default_policy().with_suffix(".json")
    if record:
        writable_file(card_path, f"the shipped policy's card {card_path} (pass --checkpoint for a table alone)")
    rows = table_rows(checkpoint, episodes, seed, straight=straight, out_dir=runs, quiet=True, log=log, env=env)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot write to {out}: {e.strerror}") from None
    copies = {runs / f"{scene}_committed" / f"topview{kind}.png": out / f"topview_{scene}{kind}{suffix}.png"
              for scene in SCENES for kind in ("", "_straight")}
    stem = f"table{suffix}"
    remove_stale_temps(out / f"{stem}.json", out / f"{stem}.md", *copies.values())
    atomic_write_bytes(out / f"{stem}.json", (json.dumps({"command": command, "rows": rows}, indent=2) + "\n").encode())
    atomic_write_bytes(out / f"{stem}.md", ("```\n" + format_table(rows) + "\n```\n").encode())
    for src, dst in copies.items():
        if src.is_file():
            atomic_write_bytes(dst, src.read_bytes())
    if record:
        card = json.loads(card_path.read_text())
        card.setdefault("success_rates", {}).update({f"table {r['label']}": r["success_rate"] for r in rows if r["policy"] == "sac"})
        card["table_command"] = command
        remove_stale_temps(card_path)
        atomic_write_bytes(card_path, (json.dumps(card, indent=2) + "\n").encode())
    return rows
