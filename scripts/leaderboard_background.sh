#!/usr/bin/env bash
# Start (or resume) the MiniGrid leaderboard sweeps in the background from a clean checkout of
# the current commit, so every record names a commit that holds exactly the code that ran.
#
#   bash scripts/leaderboard_background.sh [--workers N]     # default: the core count
#   bash scripts/leaderboard_background.sh --stop            # stop it (runs in flight resume later)
#
# A git worktree at $PAGAR_BENCH_WORKTREE (default ../pagar-bench-sweep) is created or moved
# to this checkout's HEAD (refused if that worktree has edits), with its own .venv (set up by
# scripts/env.sh on first use); scripts/leaderboard_minigrid.sh then runs there in the
# background, in a process group of its own whose id is in runs/leaderboard_minigrid.pid
# (runs/leaderboard_minigrid.lock is locked while it runs), writing results into this
# checkout's runs/ and publishing into its leaderboards/. Commit what lands here. --stop sends SIGTERM to that group (the script, the sweep of its current
# stage and the sweep's workers; SIGKILL after 60 s) and nothing else on the machine; the
# runs in flight resume from their checkpoints at the next start.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
TREE="${PAGAR_BENCH_WORKTREE:-$(dirname "$ROOT")/pagar-bench-sweep}"
PIDFILE="$ROOT/runs/leaderboard_minigrid.pid"
# Held (flock) by the script this starts and inherited by its sweep: locked exactly while one
# of them lives, whatever became of the pid in $PIDFILE (a reboot, a pid the kernel reused).
LOCKFILE="$ROOT/runs/leaderboard_minigrid.lock"
OTHERWISE="$TREE/scripts/leaderboard_minigrid.sh"  # the command line of a sweep started by hand or by an older copy
STOP_OTHERWISE="pkill -f $OTHERWISE; pkill -f \"pagar-bench sweep\""  # how to stop that one (the script, then its sweep)
# the process group of the sweep this script started, if it is still running
running_group() {
    [ -e "$LOCKFILE" ] || return 1
    if flock -n "$LOCKFILE" true; then return 1; fi
    local group
    group="$(cat "$PIDFILE" 2>/dev/null || true)"
    if [[ "$group" =~ ^[0-9]+$ ]]; then echo "$group"; else echo "?"; fi
}
if [ "${1:-}" = "--stop" ]; then
    if ! group="$(running_group)"; then
        if pgrep -f "$OTHERWISE" >/dev/null; then
            echo "a leaderboard sweep from $TREE is running that this script did not start: stop it with $STOP_OTHERWISE" >&2
            exit 1
        fi
        echo "no leaderboard sweep is running"
        exit 0
    fi
    if [ "$group" = "?" ]; then
        echo "a leaderboard sweep holds $LOCKFILE but $PIDFILE does not name its process group" \
             "(fuser -v $LOCKFILE shows it)" >&2
        exit 1
    fi
    kill -TERM -- "-$group" 2>/dev/null || true  # it may have ended on its own since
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
if pgrep -f "$OTHERWISE" >/dev/null; then
    echo "a leaderboard sweep from $TREE is running, started otherwise: stop it first ($STOP_OTHERWISE)" >&2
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
rm -f "$PIDFILE"
# setsid: a process group of its own, so --stop reaches the sweep and its workers and nothing else.
# The inner shell takes the lock (fd 9, inherited by the sweep; a second start racing this one
# exits there), writes its pid (the group's id) whole, and becomes the script.
PAGAR_BENCH_RESULTS="$ROOT/runs" PAGAR_BENCH_LEADERBOARDS="$ROOT/leaderboards" \
    setsid bash -c 'exec 9>> "$1"; flock -n 9 || { echo "a leaderboard sweep is already running" >&2; exit 2; }
                    echo $$ > "$0.tmp" && mv "$0.tmp" "$0"; exec nohup bash "$2" --no-progress "${@:3}"' \
    "$PIDFILE" "$LOCKFILE" "$TREE/scripts/leaderboard_minigrid.sh" "$@" >> "$LOG" 2>&1 < /dev/null &
for _ in $(seq 50); do [ -s "$PIDFILE" ] && break; sleep 0.1; done
if [ ! -s "$PIDFILE" ]; then
    echo "the leaderboard sweep did not start: see $LOG" >&2
    exit 1
fi
echo "leaderboard sweeps running from $TREE at $(git -C "$TREE" rev-parse --short HEAD); log: $LOG"
