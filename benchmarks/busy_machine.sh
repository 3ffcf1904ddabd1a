#!/usr/bin/env bash
# The README's two commands on a busy machine: one CPU-bound process (a Python busy loop) on the
# same cores throughout (docs/benchmarks.md, "The main job and the test suite"). Run from the repository root;
# clones it into a temporary folder, runs the README's test command as .ci/run extracts it, then
# `swarmfield reproduce` in that environment, and prints the wall time of each.
# Usage: bash benchmarks/busy_machine.sh [busy|quiet] [tests]: "quiet" runs the same without the
# busy loop (the comparison the contention target needs); "tests" stops after the test command.
set -euo pipefail
mode=${1:-busy}
only=${2:-all}
repo=$(pwd)
work=$(mktemp -d)
hog=
if [ "$mode" = busy ]; then
  python3 -c "while True: pass" &
  hog=$!
fi
trap '[ -n "$hog" ] && kill $hog; rm -rf "$work"' EXIT
git clone -q "$repo" "$work/clone"
cd "$work/clone"
cmd=$(grep -m1 -A2 '^<!-- test-command -->' README.md | tail -n 1)
start=$(date +%s)
bash -c "$cmd" > "$work/tests.log" 2>&1 && rc=0 || rc=$?
echo "test command ($mode): rc=$rc, $(( $(date +%s) - start )) s; $(tail -n 1 "$work/tests.log")"
[ "$only" = tests ] && exit 0
. .venv/bin/activate
start=$(date +%s)
swarmfield reproduce --out "$work/reproduction" > "$work/reproduce.log" 2>&1 && rc=0 || rc=$?
echo "swarmfield reproduce ($mode): rc=$rc, $(( $(date +%s) - start )) s"
