#!/usr/bin/env bash
# Create .venv (if missing) and install jppd into it: every extra (jppd[all]), PyTorch's CPU build first.
# Usage: bash scripts/setup.sh [test] [core] [first]
#   test  also the test dependencies (jppd[all,test]; what CI installs)
#   first only what the README's first command needs (jppd[joint,cbf,kalman,mcap]): a quicker install
#   core  the core alone (jppd, or jppd[test]): no torch, casadi, osqp or filterpy; the components
#         that need them still register and refuse to build with one line naming their extra
# PyTorch comes first, from its CPU wheel index, so that no multi-GB GPU build is pulled in by the
# [joint] / [ethucy] extras' "torch>=2.10".
set -euo pipefail
cd "$(dirname "$0")/.."
test=0
core=0
first=0
for arg in "$@"; do
  case "$arg" in
    test) test=1 ;;
    core) core=1 ;;
    first) first=1 ;;
    *) echo "usage: bash scripts/setup.sh [test] [core] [first]" >&2; exit 2 ;;
  esac
done
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
PIP=".venv/bin/python -m pip"
if [ "$core" = 0 ] && ! .venv/bin/python -c "import torch" >/dev/null 2>&1; then
  # --retries 0: an unreachable index fails fast and pip falls back to its other sources.
  $PIP install -q --retries 0 "torch==2.13.0" --index-url https://download.pytorch.org/whl/cpu
fi
if [ "$core" = 1 ]; then extras=""; elif [ "$first" = 1 ]; then extras="joint,cbf,kalman,mcap"; else extras="all"; fi
[ "$test" = 1 ] && extras="${extras:+$extras,}test"
$PIP install -q -e ".${extras:+[$extras]}"
have=$(.venv/bin/python -c 'import importlib.util as u
print(" ".join(m for m in ("torch", "casadi", "osqp", "filterpy") if u.find_spec(m)) or "none")')
echo "jppd${extras:+[$extras]} installed in .venv (optional modules present: $have)"
