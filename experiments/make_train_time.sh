#!/usr/bin/env bash
# `make train` as a new user runs it, timed whole, for two checkouts side by side in one call:
#
#   bash experiments/make_train_time.sh OLD_CHECKOUT NEW_CHECKOUT [OUT]
#
# Each checkout trains `python -m xuav_jax.train --name time-<label>` (what `make train` runs;
# the venv already made, here the one running this script's python) with an empty compilation
# cache of its own, one after the other, under GNU time.  Writes OUT (default
# experiments/results/make_train_time.json): per checkout its commit, wall / user / sys seconds,
# the run's training seconds, env steps, FLOPs and the policy's sha256, and the machine's load
# before each.
set -euo pipefail
old=${1:?old checkout}; new=${2:?new checkout}
here=$(cd "$(dirname "$0")/.." && pwd)
out=${3:-$here/experiments/results/make_train_time.json}
py=${PY:-$here/.venv/bin/python}
tmp=$(mktemp -d)
rows=()
for pair in "old:$old" "new:$new"; do
  label=${pair%%:*}; dir=${pair#*:}
  load=$(cut -d' ' -f1-3 /proc/loadavg)
  rm -rf "$dir/runs/time-$label"
  (cd "$dir" && XDG_CACHE_HOME="$tmp/cache-$label" /usr/bin/time -f "%e %U %S" -o "$tmp/time-$label" \
     "$py" -m xuav_jax.train --name "time-$label" >"$tmp/log-$label" 2>&1)
  read -r wall user sys <"$tmp/time-$label"
  rows+=("$("$py" - "$dir" "$label" "$wall" "$user" "$sys" "$load" <<'PY'
import hashlib, json, subprocess, sys
d, label, wall, user, sys_s, load = sys.argv[1:]
r = json.load(open(f"{d}/runs/time-{label}/result.json"))
sha = hashlib.sha256(open(f"{d}/runs/time-{label}/policy.msgpack", "rb").read()).hexdigest()
commit = subprocess.run(["git", "-C", d, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
print(json.dumps({"label": label, "commit": commit, "wall_s": float(wall), "user_s": float(user), "sys_s": float(sys_s),
                  "load_before": load, "training_wall_clock_s": r["wall_clock_s"], "env_steps": r["env_steps"],
                  "training_flops": r.get("training_flops"), "policy_env_steps": r.get("policy_env_steps"),
                  "policy_sha256": sha, "cpu": r["machine"].get("cpu_id"), "xla_flags": r["machine"].get("xla_flags")}))
PY
)")
done
printf '%s\n' "${rows[@]}" | "$py" -c "import json, sys; rows = [json.loads(l) for l in sys.stdin]; json.dump({'command': 'bash experiments/make_train_time.sh OLD NEW', 'runs': rows}, open(sys.argv[1], 'w'), indent=2)" "$out"
cat "$out"
rm -rf "$tmp"
