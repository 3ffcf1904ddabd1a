#!/usr/bin/env bash
# Reruns every command of docs/benchmarks.md, section by section, and keeps each one's output.
# Run from the repository root, in an environment with the project and its test extra installed
# (the README's test command makes one). About an hour on the 2-core machine of that page.
#
# Usage: bash benchmarks/rerun_docs.sh [--list] [SECTION ...]   (default: every section)
#   RERUN_OUT=DIR  where the outputs go (default: a new folder benchmarks-rerun-<UTC time>)
#   BEFORE_SRC=DIR the src folder of the version the before_after section compares with
#
# Each section writes SECTION.log (the command's output, with /usr/bin/time's wall time and peak
# memory where the page reports them); machine.txt records the machine and the versions. The
# figures are then copied into docs/benchmarks.md by hand, with the date printed in each log.
set -euo pipefail
cd "$(dirname "$0")/.."

sections=(main tests busy bench spin vehicles laws kernels before_after million output viewing swept sweep)
if [ "${1:-}" = "--list" ]; then
  printf '%s\n' "${sections[@]}"
  exit 0
fi
wanted=("$@")
[ ${#wanted[@]} -eq 0 ] && wanted=("${sections[@]}")
for s in "${wanted[@]}"; do
  case " ${sections[*]} " in
    *" $s "*) ;;
    *) echo "rerun_docs.sh: unknown section '$s' (--list names them)" >&2; exit 2 ;;
  esac
done

out=${RERUN_OUT:-benchmarks-rerun-$(date -u +%Y%m%dT%H%M%SZ)}
mkdir -p "$out"
out=$(cd "$out" && pwd)
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
timed() { /usr/bin/time -f "wall %e s, peak %M kB" "$@"; }

{
  date -u +"%Y-%m-%d %H:%M UTC"
  uname -srm
  nproc
  grep -m1 "model name" /proc/cpuinfo || true
  free -g | head -2
  python -c "import platform, numpy, numba, scipy; print('Python', platform.python_version(), 'numpy', numpy.__version__, 'numba', numba.__version__, 'scipy', scipy.__version__)"
  git rev-parse HEAD
} > "$out/machine.txt" 2>&1

run_section() {
  case "$1" in
    main)  # the README's first command from a fresh clone, then reproduce again warm
      git clone -q . "$scratch/main"
      cmd=$(grep -m1 -A2 '^<!-- main-command -->' README.md | tail -n 1)
      (cd "$scratch/main" && timed bash -euo pipefail -c "$cmd" \
        && . .venv/bin/activate && timed swarmfield reproduce --quiet && timed swarmfield reproduce --quick --quiet)
      ;;
    tests)  # .ci/run in a fresh clone: it prints the README's test command's time and its own
      git clone -q . "$scratch/ci"
      (cd "$scratch/ci" && timed bash .ci/run)
      ;;
    busy)  # the README's test command with and without one busy core
      bash benchmarks/busy_machine.sh busy tests
      bash benchmarks/busy_machine.sh quiet tests
      ;;
    bench)  # the run of record: one exact step, contention, every law, batches
      swarmfield bench --sizes 1e4,1e5,1e6 --steps 10 --contention --laws --batch --json
      ;;
    spin)  # the OpenMP spin settings, quiet and with one busy core, three runs each
      for setting in GOMP_SPINCOUNT=300000 GOMP_SPINCOUNT=30000 GOMP_SPINCOUNT=3000 OMP_WAIT_POLICY=PASSIVE; do
        for load in quiet busy; do
          hog=
          if [ "$load" = busy ]; then python3 -c "while True: pass" & hog=$!; fi
          for _ in 1 2 3; do
            echo "$setting $load"
            env "$setting" swarmfield bench --sizes 1e4,1e5 --steps 30 --no-baseline --json
          done
          if [ -n "$hog" ]; then kill "$hog"; fi
        done
      done
      ;;
    vehicles) python benchmarks/vehicles_timing.py ;;
    laws) python benchmarks/laws_timing.py ;;
    kernels)  # how kernel parameters are passed; the fused store's select form against branches
      python benchmarks/kernel_records.py
      NUMBA_NUM_THREADS=1 python benchmarks/store_select.py
      python benchmarks/store_select.py
      ;;
    before_after)  # bench --laws rows, the engine's kernels: an older version and this one, alternately (BEFORE_SRC: its src)
      if [ -z "${BEFORE_SRC:-}" ]; then
        echo "before_after: set BEFORE_SRC to the src folder of the version to compare with"; return 1
      fi
      python benchmarks/laws_before_after.py "$BEFORE_SRC" --sizes 20000 --threads 1 --rounds 3 --steps 10
      python benchmarks/laws_before_after.py "$BEFORE_SRC" --sizes 20000 --laws thesis --safety cbf --threads 1 --rounds 3 --steps 5
      python benchmarks/laws_before_after.py "$BEFORE_SRC" --sizes 1000000 --threads 1 --rounds 1 --steps 2
      python benchmarks/engine_before_after.py "$BEFORE_SRC" --sizes 1000000 --steps 10 --runs 64 --duration 1.0 --rounds 5 --threads 1
      ;;
    million)
      timed swarmfield run million --out "$scratch/big1" --quiet
      timed swarmfield run million --out "$scratch/big2" --video --quiet
      ls -l "$scratch/big1/metrics.json" "$scratch/big1/agents.parquet"
      # the per-step cost with every metric on the fly: 50 steps less 2 (the start and the summary
      # cancel), then the bench's exact step in the same hour
      python - <<'PY'
import time

from swarmfield import load_scenario, simulate
from swarmfield.metrics.summary import summary

wall = {}
for steps in (2, 50):
    start = time.perf_counter()
    summary(simulate(load_scenario("million", [f"duration={steps / 1000}"])))
    wall[steps] = time.perf_counter() - start
print(f"million with every metric: {(wall[50] - wall[2]) / 48:.3f} s a step")
PY
      swarmfield bench --sizes 1e6 --steps 10 --no-baseline --json
      ;;
    output)
      timed swarmfield run head_on --out "$scratch/head_on" --quiet
      for duration in 100 400; do  # 10^5 and 4 x 10^5 steps of 1 ms, every 1000th kept
        timed swarmfield run case1 --set swarm.formation.ring.count=2 --set recording.every=1000 \
          --set duration=$duration --out "$scratch/streamed_$duration" --quiet
      done
      ;;
    viewing)
      timed swarmfield run case1 --quiet
      timed swarmfield run case1 --out "$scratch/t1" --quiet
      timed swarmfield run case1 --out "$scratch/t2" --video --quiet
      timed swarmfield run case1 --out "$scratch/t3" --gif --quiet
      ;;
    swept)
      for pass in 1 2; do
        echo "pass $pass"
        python benchmarks/swept_cost.py with
        python benchmarks/swept_cost.py without
      done
      ;;
    sweep) timed swarmfield sweep case1-safety-map --out "$scratch/map" --quiet ;;
  esac
}

for s in "${wanted[@]}"; do
  echo "+ $s ($(date -u +%H:%M) UTC)"
  { date -u +"%Y-%m-%d %H:%M UTC"; run_section "$s"; } > "$out/$s.log" 2>&1 \
    || echo "rerun_docs.sh: section $s failed; see $out/$s.log" >&2
done
echo "rerun_docs.sh: outputs in $out"
