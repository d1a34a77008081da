#!/usr/bin/env bash
# Create (or update) the project's virtual environment in .venv and install skyrelay into it.
# Idempotent: re-running only reinstalls when pyproject.toml or constraints.txt changed.
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-python3.11}
if ! command -v "$PY" >/dev/null 2>&1; then
  echo "setup.sh: $PY not found; install Python 3.11 or set PYTHON=/path/to/python3.11" >&2
  exit 1
fi
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.skyrelay-installed
want=$(cat pyproject.toml constraints.txt | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ] || ! .venv/bin/python -c "import envs, baselines, agents" >/dev/null 2>&1; then
  .venv/bin/python -m pip install --quiet --upgrade "pip>=24"
  .venv/bin/python -m pip install --quiet -c constraints.txt -e ".[dev]"
  echo "$want" > "$stamp"
  # compile the numba kernels into their on-disk cache once (about a minute on 2 cores), so that the
  # first plan and each test worker load them instead of compiling them
  .venv/bin/python -m agents.warmup \
    || echo "setup.sh: compiling the numba kernels failed; they compile on first use instead" >&2
fi
