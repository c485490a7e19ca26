#!/usr/bin/env bash
# Quick start: set up a virtual environment, start the emulated cabinet, run the demo client.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then python3 -m venv .venv; fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e ".[emulator]"
.venv/bin/iiwa-emulator --port "${IIWA_PORT:-12225}" --log-level WARNING > .venv/emulator.log 2>&1 &
emulator=$!
trap 'kill $emulator 2>/dev/null; wait $emulator 2>/dev/null || true' EXIT
for _ in $(seq 100); do grep -q ready .venv/emulator.log 2>/dev/null && break; sleep 0.1; done
.venv/bin/python examples/demo.py --port "${IIWA_PORT:-12225}"
