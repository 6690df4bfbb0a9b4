"""Ship a trained run's policy as the default ``assets/policies/suburban_sac.msgpack``.

``python -m experiments.ship_policy --run runs/<name> [--result experiments/results/train_cpu.json]``
copies the run's exported policy and writes its JSON card (config, env steps, measured success
rates, training time, device, git commit), and copies the run's ``result.json`` to ``--result``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
POLICY = ROOT / "assets" / "policies" / "suburban_sac"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.ship_policy", description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="run folder holding policy.msgpack, policy.json, result.json")
    p.add_argument("--result", default=None, help="copy the run's result.json here (e.g. experiments/results/train_cpu.json)")
    p.add_argument("--make-command", default="make train", help="the command that made the run, for the record")
    p.add_argument("--git-commit", default=None, help="commit the run was trained at (default: HEAD now)")
    args = p.parse_args(argv)
    run = Path(args.run)
    for name in ("policy.msgpack", "policy.json", "result.json"):
        if not (run / name).is_file():
            print(f"error: {run / name} does not exist", file=sys.stderr)
            return 2
    result = json.loads((run / "result.json").read_text())
    card = json.loads((run / "policy.json").read_text())
    commit = args.git_commit or subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
    card.update({
        "trained_by": args.make_command,
        "training_wall_clock_s": result["wall_clock_s"],
        "process_wall_clock_s": result.get("process_wall_clock_s"),
        "training_env_steps": result["env_steps"],
        "device": result["device"],
        "git_commit": commit,
        "success_rates": {"suburban_train_final_eval_100": result["final_success_rate"]},
    })
    if "env_config" in result:  # runs record the env's settings (reward constants included)
        card["reward"] = result["env_config"].get("reward")
    else:  # older runs: the defaults at the training commit, which must be the ones checked out
        import dataclasses

        from xuav_jax.reward import RewardConfig

        card["reward"] = dataclasses.asdict(RewardConfig())
        card["reward_source"] = "xuav_jax.reward.RewardConfig defaults when shipped (the run did not record them)"
    POLICY.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(run / "policy.msgpack", POLICY.with_suffix(".msgpack"))
    card["weights"] = POLICY.with_suffix(".msgpack").name
    POLICY.with_suffix(".json").write_text(json.dumps(card, indent=2) + "\n")
    if args.result:
        result["make_command"] = args.make_command
        result["git_commit"] = commit
        Path(args.result).write_text(json.dumps(result, indent=2) + "\n")
    print(f"shipped {run} -> {POLICY.with_suffix('.msgpack')} (final success {result['final_success_rate']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
