#!/usr/bin/env bash
# Start again, on this machine (a new one included), the long jobs that outlive a machine:
# every expert-training run carried in carry/ (one core each, `scripts/train_locomotion.py resume`) and the
# MiniGrid leaderboard sweep on the cores left (scripts/leaderboard_background.sh, at least one
# worker). Both pick up from what is committed: the carries, and the published records.
#
#   bash scripts/resume_background.sh                 # then: tail -f runs/experts/*.log runs/leaderboard_minigrid.log
#
# A job already running is left alone. Stop them with
#   pkill -f "train_locomotion(\.py)? (train|resume)"; bash scripts/leaderboard_background.sh --stop
# and commit carry/ (its checkpoints) and leaderboards/ (the records that landed) before the machine goes.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
mkdir -p runs/experts
cores=$(python -c "import os; print(len(os.sched_getaffinity(0)))")
training=0
for state in carry/*/checkpoint/state.json; do
    [ -e "$state" ] || continue
    run="$(basename "$(dirname "$(dirname "$state")")")"
    if ! python -c 'import json, sys; s = json.load(open(sys.argv[1])); sys.exit(s["num_timesteps"] >= s["config"]["steps"])' "$state"; then
        echo "[pagar-bench] carry/$run: at its --steps already (resume carry/$run --steps N to go further)"
        continue
    fi
    training=$((training + 1))
    # started by resume or by its train ... --carry command (of scripts/train_locomotion.py, or of
    # the package module it was before it moved there): a second one would train the same folder
    if pgrep -f "train_locomotion(\.py)? (train|resume) .*carry/$run/?( |$)" >/dev/null; then
        echo "[pagar-bench] carry/$run: already training"
        continue
    fi
    nohup python scripts/train_locomotion.py resume "carry/$run" >> "runs/experts/$run.log" 2>&1 &
    echo "[pagar-bench] carry/$run: training in the background (log runs/experts/$run.log)"
done
workers=$((cores - training))
if [ "$workers" -lt 1 ]; then workers=1; fi
if pgrep -f "leaderboard_minigrid.sh" >/dev/null; then
    echo "[pagar-bench] the leaderboard sweep is already running"
else
    bash scripts/leaderboard_background.sh --workers "$workers"
fi
