#!/usr/bin/env bash
# Set up (first time) and run the main job: the paper's Case 1 (tuned gains, adaptive LLC) through the ROS 2 node graph.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
exec .venv/bin/pbn run --config config/case1.yaml --out "${1:-runs/case1}"
