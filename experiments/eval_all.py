"""Table I, reproduced and extended: the shipped policy and the straight baseline on every scene.

``python -m experiments.eval_all [--episodes 100] [--scene-seeds 1,2,3]`` evaluates (with
``xuav_jax.eval.evaluate``) the committed suburban and urban scenes and the layouts of
``--scene-seeds`` of each kind, which training never saw, for both the SAC policy and the
fly-straight baseline; writes ``experiments/results/eval_table.json`` and ``eval_table.md``
(the paper's table layout) and the top-view figures of the committed scenes; when it scores
the shipped policy (no ``--checkpoint``), the policy's card records each row's success rate.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.eval_all", description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=100, help="episodes per row")
    p.add_argument("--seed", type=int, default=0, help="goal/heading seed")
    p.add_argument("--scene-seeds", default="1,2,3", help="comma-separated unseen layout seeds per kind")
    p.add_argument("--checkpoint", default=None, help="policy (default: the shipped one)")
    p.add_argument("--tag", default="", help="another policy's table: eval_table_<tag>.json/.md, no straight rows, no top views")
    args = p.parse_args(argv)
    from xuav_jax.eval import evaluate, format_table

    seeds = [None] + [int(s) for s in args.scene_seeds.split(",") if s]
    rows, timings = [], []
    for scene in ("suburban", "urban"):
        for scene_seed in seeds:
            for policy in ("sac",) if args.tag else ("sac", "straight"):
                out = Path("runs") / ("eval_all" + (f"_{args.tag}" if args.tag else "")) / f"{scene}_{'committed' if scene_seed is None else scene_seed}"
                t = time.perf_counter()
                row = evaluate(scene, args.episodes, args.seed, scene_seed, policy, args.checkpoint, out, quiet=True,
                               plot=scene_seed is None and not args.tag)
                row["wall_s_including_env_build_and_compile"] = round(time.perf_counter() - t, 1)
                rows.append(row)
                print(format_table([row]).splitlines()[-1], flush=True)
                if scene_seed is None and not args.tag:
                    tag = "" if policy == "sac" else "_straight"
                    shutil.copyfile(out / f"topview{tag}.png", RESULTS / f"topview_{scene}{tag}.png")
    table = format_table(rows)
    print("\n" + table)
    stem = f"eval_table_{args.tag}" if args.tag else "eval_table"
    (RESULTS / f"{stem}.json").write_text(json.dumps({
        "command": "python -m experiments.eval_all " + " ".join(argv if argv is not None else sys.argv[1:]),
        "rows": rows}, indent=2) + "\n")
    (RESULTS / f"{stem}.md").write_text("```\n" + table + "\n```\n")
    if args.checkpoint is None and not args.tag:  # the shipped policy: its card records what it scored
        card_path = Path(__file__).resolve().parent.parent / "assets" / "policies" / "suburban_sac.json"
        card = json.loads(card_path.read_text())
        card.setdefault("success_rates", {}).update(
            {f"eval {r['label']}": r["success_rate"] for r in rows if r["label"].split()[-1] != "straight"})
        card["eval_command"] = "python -m experiments.eval_all " + " ".join(argv if argv is not None else sys.argv[1:])
        card_path.write_text(json.dumps(card, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
