#!/usr/bin/env bash
# Set up (first run only) and run the quick end-to-end demo. Extra arguments go to
# `pagar-bench demo` (see `pagar-bench demo --help`).
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
exec pagar-bench demo "$@"
