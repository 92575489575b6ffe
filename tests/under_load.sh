#!/bin/sh
# Run the test suite (the README's `.venv/bin/pytest`) with every core busy:
# one CPU-burning process per core (nproc of them, `sha256sum /dev/zero`),
# started here and killed by PID when the script exits, however it exits.
# Timing-sensitive tests must hold on a loaded machine, not only an idle one.
#
#   tests/under_load.sh [--venv DIR] [--times N] [--burners K] [-- PYTEST_ARGS...]
#
#   --venv DIR    the virtual environment whose bin/pytest runs (default .venv
#                 in the repository)
#   --times N     run the suite N times in a row, stopping at the first failure
#                 (default 1)
#   --burners K   CPU burners (default: nproc)
#   PYTEST_ARGS   passed to pytest (default: none, the whole suite), e.g.
#                 tests/core/test_paper_law.py -q
#
# Exit status: pytest's status of the first failing run, 0 if all passed,
# 2 on a usage error.

set -u

usage() {
    sed -n '7,15p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
}

here=$(cd "$(dirname "$0")/.." && pwd)
venv="$here/.venv"
times=1
burners=$(nproc)
while [ $# -gt 0 ]; do
    case "$1" in
        --venv) [ $# -ge 2 ] || usage; venv=$2; shift 2 ;;
        --times) [ $# -ge 2 ] || usage; times=$2; shift 2 ;;
        --burners) [ $# -ge 2 ] || usage; burners=$2; shift 2 ;;
        --) shift; break ;;
        -h|--help) usage ;;
        *) break ;;
    esac
done
case "$times" in ''|*[!0-9]*|0) echo "under_load.sh: --times must be a positive integer" >&2; exit 2 ;; esac
case "$burners" in ''|*[!0-9]*) echo "under_load.sh: --burners must be an integer" >&2; exit 2 ;; esac
pytest="$venv/bin/pytest"
if [ ! -x "$pytest" ]; then
    echo "under_load.sh: no pytest at $pytest (make the venv as the README says, or --venv DIR)" >&2
    exit 2
fi

pids=""
runner=""
cleanup() {
    if [ -n "$runner" ]; then  # a signal during a run: pytest goes first
        kill "$runner" 2>/dev/null
        wait "$runner" 2>/dev/null
        runner=""
    fi
    for pid in $pids; do
        kill "$pid" 2>/dev/null
    done
    for pid in $pids; do
        wait "$pid" 2>/dev/null
    done
    pids=""
}
trap cleanup EXIT
trap 'cleanup; exit 130' INT
trap 'cleanup; exit 143' TERM HUP

i=0
while [ "$i" -lt "$burners" ]; do
    sha256sum /dev/zero >/dev/null 2>&1 &
    pids="$pids $!"
    i=$((i + 1))
done
echo "under_load.sh: $burners CPU burners on $(nproc) cores (PIDs$pids)"

cd "$here" || exit 2
run=1
while [ "$run" -le "$times" ]; do
    echo "under_load.sh: run $run of $times: $pytest $*"
    start=$(date +%s)
    # In the background and waited for, so that a signal to this script is
    # handled at once (sh runs traps only between foreground commands).
    "$pytest" "$@" &
    runner=$!
    wait "$runner"
    status=$?
    runner=""
    echo "under_load.sh: run $run of $times: exit $status after $(( $(date +%s) - start )) s"
    if [ "$status" -ne 0 ]; then
        echo "under_load.sh: stopped at the first failure (run $run of $times)" >&2
        exit "$status"
    fi
    run=$((run + 1))
done
echo "under_load.sh: all $times run(s) passed under load"
exit 0
