#!/usr/bin/env bash
# Start (or resume) the issue-8 leaderboard sweeps in the background from a clean checkout of
# the current commit, so every record names a commit that holds exactly the code that ran.
#
#   bash scripts/leaderboard_background.sh [--workers N]     # default: the core count
#   bash scripts/leaderboard_background.sh --stop            # stop it (runs in flight resume later)
#
# A git worktree at $PAGAR_BENCH_WORKTREE (default ../pagar-bench-sweep) is created or moved
# to this checkout's HEAD (refused if that worktree has edits), with its own .venv (set up by
# scripts/env.sh on first use); scripts/leaderboard_minigrid.sh then runs there in the
# background, in a process group of its own whose id is in runs/leaderboard_minigrid.pid,
# writing results into this checkout's runs/ and publishing into its leaderboards/. Commit
# what lands here. --stop sends SIGTERM to that group (the script, the sweep of its current
# stage and the sweep's workers; SIGKILL after 60 s) and nothing else on the machine; the
# runs in flight resume from their checkpoints at the next start.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
TREE="${PAGAR_BENCH_WORKTREE:-$(dirname "$ROOT")/pagar-bench-sweep}"
PIDFILE="$ROOT/runs/leaderboard_minigrid.pid"
# the process group of the sweep this script started, if any of it is still alive
running_group() {
    local group
    group="$(cat "$PIDFILE" 2>/dev/null)" || return 1
    [[ "$group" =~ ^[0-9]+$ ]] && pgrep -g "$group" >/dev/null && echo "$group"
}
if [ "${1:-}" = "--stop" ]; then
    if ! group="$(running_group)"; then
        echo "no leaderboard sweep started by this script is running (see $PIDFILE)"
        exit 0
    fi
    kill -TERM -- "-$group"
    for _ in $(seq 60); do
        pgrep -g "$group" >/dev/null || break
        sleep 1
    done
    if pgrep -g "$group" >/dev/null; then
        echo "still running after 60 s: SIGKILL" >&2
        kill -KILL -- "-$group" 2>/dev/null || true
    fi
    rm -f "$PIDFILE"
    echo "stopped the leaderboard sweep (process group $group); runs in flight resume from their checkpoints at the next start"
    exit 0
fi
if group="$(running_group)"; then
    echo "a leaderboard sweep is already running (process group $group; stop it: bash $0 --stop)" >&2
    exit 2
fi
if pgrep -f "$TREE/scripts/leaderboard_minigrid.sh" >/dev/null; then  # started by hand, or by an older copy of this script
    echo "a leaderboard sweep from $TREE is running, started otherwise: stop it first (pkill -f $TREE/scripts/leaderboard_minigrid.sh; pkill -f \"pagar-bench sweep\")" >&2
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
# setsid: a process group of its own, so --stop reaches the sweep and its workers and nothing else;
# the inner shell writes its pid (the group's id) and becomes the script
PAGAR_BENCH_RESULTS="$ROOT/runs" PAGAR_BENCH_LEADERBOARDS="$ROOT/leaderboards" \
    setsid bash -c 'echo $$ > "$0"; exec nohup bash "$1" --no-progress "${@:2}"' \
    "$PIDFILE" "$TREE/scripts/leaderboard_minigrid.sh" "$@" >> "$LOG" 2>&1 < /dev/null &
for _ in $(seq 50); do [ -s "$PIDFILE" ] && break; sleep 0.1; done
echo "leaderboard sweeps running from $TREE at $(git -C "$TREE" rev-parse --short HEAD); log: $LOG"
