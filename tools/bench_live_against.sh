#!/bin/bash
# `dojo bench live` of this checkout beside another commit's, alternated on one machine:
#   tools/bench_live_against.sh COMMIT DATA_DIR [RUNS]
# DATA_DIR holds a calibrated simulated studio (calibrations/sim-eight-0.toml, written by
# the first `dojo train` or `dojo demo` there). The other commit is checked out in a
# temporary worktree and run with this checkout's environment (.venv).
set -euo pipefail
base=${1:?a commit to compare with}
data=${2:?a data folder with calibrations/sim-eight-0.toml}
runs=${3:-2}
here=$(cd "$(dirname "$0")/.." && pwd)
tree=$(mktemp -d)
trap 'git -C "$here" worktree remove --force "$tree"' EXIT
git -C "$here" worktree add --quiet --detach "$tree" "$base"
for i in $(seq "$runs"); do
  for side in "$base:$tree" "this checkout:$here"; do
    name=${side%%:*}
    dir=${side#*:}
    echo "=== $name, run $i"
    (cd "$dir" && PYTHONPATH="$dir" "$here/.venv/bin/python" -m trainer.cli bench live --no-doc \
      --data-dir "$data" --calibration "$data/calibrations/sim-eight-0.toml" 2>/dev/null)
  done
done
