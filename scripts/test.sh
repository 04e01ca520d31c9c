#!/usr/bin/env bash
# Run the lint and the whole test suite (unit tests of every package, then system tests).
set -eo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
# shellcheck disable=SC1091
. scripts/env.sh
ruff check src test bench scripts examples
exec python -m pytest "$@"
