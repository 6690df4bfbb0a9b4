#!/usr/bin/env bash
# `make train --seed s` for each seed, as a user runs it, then Table I of every run's policy.
#
#   bash experiments/train_seeds.sh [SEEDS] [PARALLEL]     # default: 0-7, 2 at a time
#
# Each seed is its own `python -m xuav_jax.train --seed s --name cpu-seed<s>` process (what
# `make train ARGS="--seed s"` runs), pinned to one core when PARALLEL runs share the machine:
# the CPU numerics are pinned (xuav_jax.machine), so a run's bytes do not depend on its core
# count.  A run folder that already holds a finished run is kept; a stopped one is resumed.
# Then `python -m xuav_jax.release runs` scores every policy on every Table I row into
# results/make_train_seeds.{json,md,png} (SCORE=0: train only).  Logs: runs/cpu-seed<s>.log.
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${1:-0-7}
parallel=${2:-2}
py=${PY:-.venv/bin/python}
# the seeds as every command reads them (distinct, in [0, 2**32)): one line and exit 2 otherwise
list=$("$py" -c "import sys; from xuav_jax.cli import seed_list
try: print(' '.join(map(str, seed_list(sys.argv[1]))))
except Exception as e: sys.exit(f'error: {e}')" "$seeds") || exit 2
case "$parallel" in ''|*[!0-9]*|0) echo "error: PARALLEL must be a positive integer, got '$parallel'" >&2; exit 2 ;; esac
mkdir -p runs
cores=$(nproc)
declare -A on_core  # core -> pid of the run pinned there
free_core() {  # wait until fewer than $parallel runs go on, then print a core none of them holds
  while :; do
    for c in $(seq 0 $((parallel - 1))); do
      pid=${on_core[$c]:-}
      if [ -z "$pid" ] || ! kill -0 "$pid" 2>/dev/null; then echo $((c % cores)); return; fi
    done
    sleep 5
  done
}
for s in $list; do
  name=cpu-seed$s
  if [ -f runs/$name/result.json ]; then echo "seed $s: runs/$name is finished"; continue; fi
  c=$(free_core)
  resume=(); [ -f runs/$name/checkpoint.msgpack ] && resume=(--resume)
  pin=(); [ "$parallel" -gt 1 ] && pin=(taskset -c "$c")
  echo "seed $s: training into runs/$name (log runs/$name.log)"
  "${pin[@]}" "$py" -m xuav_jax.train --seed "$s" --name "$name" "${resume[@]}" >"runs/$name.log" 2>&1 &
  on_core[$c]=$!
done
wait
[ "${SCORE:-1}" = 1 ] || exit 0  # SCORE=0: train only
dirs=(); for s in $list; do dirs+=(runs/cpu-seed$s); done
"$py" -m xuav_jax.release runs "${dirs[@]}" --out results/make_train_seeds
