#!/usr/bin/env bash
# Create .venv (if missing) and install jppd into it, with PyTorch's CPU build.
# Usage: bash scripts/setup.sh [test]    ("test" also installs the test dependencies)
# PyTorch comes first, from its CPU wheel index, so that no multi-GB GPU build is pulled in.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
PIP=".venv/bin/python -m pip"
if ! .venv/bin/python -c "import torch" >/dev/null 2>&1; then
  # --retries 0: an unreachable index fails fast and pip falls back to its other sources.
  $PIP install -q --retries 0 "torch==2.13.0" --index-url https://download.pytorch.org/whl/cpu
fi
extras=""
[ "${1:-}" = "test" ] && extras="[test]"
$PIP install -q -e ".${extras}"
echo "jppd installed in .venv ($(.venv/bin/python -c 'import torch; print("torch", torch.__version__)'))"
