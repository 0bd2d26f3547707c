#!/usr/bin/env bash
# Set up (idempotent) and run the whole test suite against the real simulators.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# LeRobot's own venv (Python 3.12, ~3-4 min and 5.6 GB the first time, a no-op after): tests/test_lerobot.py
# runs lerobot for real. A failure stops the run with the set-up script's one-line error.
bash scripts/setup_lerobot.sh || { echo "[test] scripts/setup_lerobot.sh failed (above): tests/test_lerobot.py needs .venv-lerobot" >&2; exit 2; }
export MUJOCO_GL="${MUJOCO_GL:-egl}"
exec .venv/bin/python -m pytest -q -p no:cacheprovider "$@"
