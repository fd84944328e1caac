#!/usr/bin/env bash
# Start (or resume) the issue-8 leaderboard sweeps in the background from a clean checkout of
# the current commit, so every record names a commit that holds exactly the code that ran.
#
#   bash scripts/leaderboard_background.sh [--workers N]     # default: the core count
#
# A git worktree at $PAGAR_BENCH_WORKTREE (default ../pagar-bench-sweep) is created or moved
# to this checkout's HEAD (refused if that worktree has edits), with its own .venv (set up by
# scripts/env.sh on first use); scripts/leaderboard_minigrid.sh then runs there in the
# background, writing results into this checkout's runs/ and publishing into its
# leaderboards/. Commit what lands here. Stop it with
#   pkill -f leaderboard_minigrid.sh; pkill -f "pagar-bench sweep"
# (the script, then the sweep of its current stage; the sweep's workers die with it); the
# runs in flight resume from their checkpoints at the next start.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
TREE="${PAGAR_BENCH_WORKTREE:-$(dirname "$ROOT")/pagar-bench-sweep}"
if pgrep -f "leaderboard_minigrid.sh" >/dev/null; then
    echo "a leaderboard sweep is already running (stop it: pkill -f leaderboard_minigrid.sh; pkill -f \"pagar-bench sweep\")" >&2
    exit 2
fi
if [ ! -e "$TREE/.git" ]; then
    git -C "$ROOT" worktree add --detach "$TREE" HEAD
elif [ -n "$(git -C "$TREE" status --porcelain --untracked-files=no)" ]; then
    echo "$TREE has uncommitted edits: its records would not name their code; clean it first" >&2
    exit 2
else
    git -C "$TREE" checkout --quiet --detach "$(git -C "$ROOT" rev-parse HEAD)"
fi
mkdir -p "$ROOT/runs"
LOG="$ROOT/runs/leaderboard_minigrid.log"
PAGAR_BENCH_RESULTS="$ROOT/runs" PAGAR_BENCH_LEADERBOARDS="$ROOT/leaderboards" \
    nohup bash "$TREE/scripts/leaderboard_minigrid.sh" --no-progress "$@" >> "$LOG" 2>&1 &
echo "leaderboard sweeps running from $TREE at $(git -C "$TREE" rev-parse --short HEAD); log: $LOG"
