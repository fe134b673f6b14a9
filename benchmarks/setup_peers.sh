#!/usr/bin/env bash
# Create the benchmark-only virtual environment for the peer trackers (roboflow `trackers`).
#
# `trackers` depends on GUI OpenCV (opencv-python) and supervision, which must never enter the
# project's .venv (it holds opencv-python-headless; both wheels install the same `cv2` module).
# So the peers live in their own venv, by default .venv-peers/ at the repository root, and
# benchmarks/run.py calls them in a subprocess (benchmarks/peer_worker.py) with that python.
#
# Usage: bash benchmarks/setup_peers.sh [VENV_DIR]     (idempotent; `make bench-peers` style)
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
VENV="${1:-$ROOT/.venv-peers}"
PYTHON="${PYTHON:-python3}"
STAMP="$VENV/.installed-trackers-2.6.1"
if [[ -f "$STAMP" ]]; then
  echo "peers venv ready: $VENV"
  exit 0
fi
"$PYTHON" -m venv "$VENV"
"$VENV/bin/pip" install -q --upgrade pip
"$VENV/bin/pip" install -q "trackers==2.6.1"
"$VENV/bin/python" -c "import trackers; from trackers import ByteTrackTracker, BoTSORTTracker; print('trackers', trackers.__version__ if hasattr(trackers, '__version__') else '2.6.1')"
touch "$STAMP"
echo "peers venv ready: $VENV"
