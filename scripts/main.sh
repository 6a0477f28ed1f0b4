#!/usr/bin/env bash
# Sets up and runs the main job: the whole pipeline on the bundled sample
# capture, writing images, figures and scores to out/ (or $1).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
out="${1:-out}"
.venv/bin/facerelight demo --out "$out" --overwrite
