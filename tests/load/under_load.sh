#!/usr/bin/env bash
# The under-load check (tests/README.md): make report and make test, ROUNDS times each, in a fresh
# clone, with stress-ng keeping more CPU workers busy than the machine has cores. Each notebook
# must stay within MAX_SLOWDOWN times its unloaded time (measured first, in the same clone).
# Usage: tests/load/under_load.sh [ROUNDS] [CPU_WORKERS]     (defaults: 3 and 4)
set -euo pipefail
rounds=${1:-3}
workers=${2:-4}
max_slowdown=3
command -v stress-ng >/dev/null || { echo "under_load: stress-ng is missing (apt-get install stress-ng)"; exit 2; }
repo=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
work=$(mktemp -d)
stress=
# on failure the logs stay in $work (named at the end); a pass leaves nothing behind
trap '[ -n "$stress" ] && kill "$stress" 2>/dev/null; [ "${status:-1}" = 0 ] && rm -rf "$work"' EXIT
git clone -q "$repo" "$work/clone"
cd "$work/clone"

notebook_times() {  # "name seconds" per notebook, from the report's own progress lines
    sed -n 's/^ *\([0-9][0-9]_[A-Za-z0-9_]*\.ipynb\) (\([0-9.]*\) s)$/\1 \2/p' "$1"
}

echo "under_load: unloaded report (the reference times)"
make report > "$work/report-unloaded.log" 2>&1
notebook_times "$work/report-unloaded.log" > "$work/unloaded.txt"
cat "$work/unloaded.txt"

stress-ng --cpu "$workers" --timeout 0 > /dev/null 2>&1 &
stress=$!
status=0
for round in $(seq 1 "$rounds"); do
    echo "under_load: round $round of $rounds, stress-ng --cpu $workers"
    rm -rf reports/*.html
    if ! make report > "$work/report-$round.log" 2>&1; then
        echo "under_load: make report FAILED (log: $work/report-$round.log)"; tail -5 "$work/report-$round.log"; status=1
    fi
    notebook_times "$work/report-$round.log" | while read -r name loaded; do
        unloaded=$(awk -v n="$name" '$1 == n {print $2}' "$work/unloaded.txt")
        verdict=$(awk -v a="$loaded" -v b="$unloaded" -v m="$max_slowdown" 'BEGIN {print (a <= m * b) ? "ok" : "TOO SLOW"}')
        echo "  $name: $loaded s loaded, $unloaded s unloaded: $verdict"
        [ "$verdict" = ok ] || echo "$name" >> "$work/too_slow"
    done
    [ -e "$work/too_slow" ] && status=1
    if ! make test > "$work/test-$round.log" 2>&1; then
        echo "under_load: make test FAILED"; tail -5 "$work/test-$round.log"; status=1
    else
        tail -1 "$work/test-$round.log"
    fi
done
[ "$status" = 0 ] && echo "under_load: PASS ($rounds rounds)" || echo "under_load: FAIL (logs in $work)"
exit "$status"
