#!/usr/bin/env bash
# Set up (first time) and run the main job: the paper's Case 1 (tuned gains, adaptive LLC) through
# the ROS 2 node graph, recorded to an MCAP bag.
#   bash tools/demo.sh [OUT]  ->  OUT.mcap (the bag) and OUT/ (metrics.json, figures, report.html)
# Run again, it replaces the previous demo's bag and folder (--force: pbn run never overwrites a
# bag without it); give another OUT to keep both.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
out="${1:-runs/case1}"
exec .venv/bin/pbn run --config config/case1.yaml --record "$out.mcap" --out "$out" --force
