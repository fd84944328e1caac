#!/usr/bin/env bash
# The paper's MiniGrid leaderboard: suites minigrid (DoorKey-6x6 and
# SimpleCrossingS9N1, 1 and 10 demos) and minigrid-transfer (S9N1's demos, learned on S9N2,
# S9N3, FourRooms), all six algorithms, as resumable sweeps in an order that gives a useful
# board early: 5 seeds of each stage first (one task at a time), then seeds 5-9. Each finished
# run is published into leaderboards/ as it lands (sweep --publish-to); after every stage the
# tables of the README and docs/ are refreshed; commit what landed.
#
# Days on 2 cores. Kill it at any moment (Ctrl-C, kill -9) and run it again: finished runs are
# never redone, the runs in flight resume from their last checkpoint. Extra arguments go to
# every sweep (e.g. --workers 1, --dry-run). For records that name a clean commit, run it
# from a checkout nobody edits (e.g. a `git worktree`), with PAGAR_BENCH_RESULTS (the results
# folder) and PAGAR_BENCH_LEADERBOARDS (where to publish; README and docs/ are refreshed only when
# that is this checkout's leaderboards/) pointing into the working checkout.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
RESULTS="${PAGAR_BENCH_RESULTS:-runs}"
OUT="${PAGAR_BENCH_LEADERBOARDS:-leaderboards}"
case " $* " in *" --dry-run "*) dry=1 ;; *) dry=0 ;; esac
# each finished run is published into $OUT as it lands (commit it from there); after a stage, the tables of the
# README and docs/ are refreshed from it
if [ "$dry" = 1 ]; then each=(); else each=(--publish-to "$OUT"); fi
refresh_readme() {
    if [ "$dry" = 0 ] && [ "$OUT" = leaderboards ]; then python scripts/update_readme.py; fi
}
# A new machine has no results folder, but the published records are committed: they are the
# sweep's own records (publish copies them), so they seed it and are not run again. A record
# already in the results folder is kept as it is.
for suite in minigrid minigrid-transfer; do
    if [ -d "$OUT/runs/$suite" ]; then
        copied=0
        for record in "$OUT/runs/$suite"/*.json; do
            [ -e "$record" ] || continue
            target="$RESULTS/$suite/runs/$(basename "$record")"
            if [ ! -e "$target" ]; then
                copied=$((copied + 1))
                if [ "$dry" = 0 ]; then  # whole or not at all: a kill mid-copy leaves no torn record
                    mkdir -p "$RESULTS/$suite/runs"
                    cp "$record" "$RESULTS/$suite/runs/.seed.$(basename "$record").tmp"
                    mv "$RESULTS/$suite/runs/.seed.$(basename "$record").tmp" "$target"
                fi
            fi
        done
        if [ "$dry" = 0 ]; then
            echo "[pagar-bench] $suite: $copied published records copied into $RESULTS/$suite/runs"
        else
            echo "[pagar-bench] $suite: dry run, $copied published records not copied (counted as missing below)"
        fi
    fi
done
for seeds in 0-4 5-9; do
    for task in PAGAR/DoorKey-6x6-v0 PAGAR/SimpleCrossingS9N1-v0; do
        pagar-bench sweep --suite minigrid --tasks "$task" --seeds "$seeds" --results "$RESULTS/minigrid" "${each[@]}" "$@"
        refresh_readme
    done
    # task by task, the claim's tasks first, so each task's verdict lands as soon as it can
    for task in PAGAR/SimpleCrossingS9N2-v0 PAGAR/SimpleCrossingS9N3-v0 PAGAR/FourRooms-v0; do
        pagar-bench sweep --suite minigrid-transfer --tasks "$task" --seeds "$seeds" \
            --results "$RESULTS/minigrid-transfer" "${each[@]}" "$@"
        refresh_readme
    done
done
git -C "$(dirname "$OUT")" status --short "$OUT" README.md docs
