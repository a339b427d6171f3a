#!/usr/bin/env bash
# Set up (first time) and run the tests.
#   bash tools/test.sh [PYTEST ARGS]         the unit lane: no processes, no DDS graph, no dask
#                                            cluster, no 120 s closed loops (-m "not graph and not slow")
#   bash tools/test.sh --all [PYTEST ARGS]   every test (what CI runs, .ci/run)
set -euo pipefail
cd "$(dirname "$0")/.."
lane=(-m "not graph and not slow")
if [ "${1:-}" = "--all" ]; then
  lane=()
  shift
fi
bash tools/setup.sh
exec .venv/bin/python -m pytest -q "${lane[@]}" "$@"
