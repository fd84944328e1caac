#!/usr/bin/env bash
# The first small real leaderboard: GAIL against PAGAR-GAIL on DoorKey-6x6 and
# SimpleCrossingS9N1, 10 demonstrations, seeds 0-2, 300k frames a run (suite minigrid-small,
# tasks/suites.py), as a resumable sweep into runs/minigrid-small, published into
# leaderboards/ (tables, plots, index.html) and the tables of the README and docs/ refreshed.
#
# Kill it at any moment (Ctrl-C, kill -9) and run it again: only the missing runs are run.
# Extra arguments go to the sweep, e.g. --workers 1 or --dry-run.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
RESULTS="${PAGAR_BENCH_RESULTS:-runs/minigrid-small}"
pagar-bench sweep --suite minigrid-small --results "$RESULTS" "$@"
case " $* " in *" --dry-run "*) exit 0 ;; esac
pagar-bench publish "$RESULTS" --out leaderboards
python scripts/update_readme.py
git status --short leaderboards README.md docs
