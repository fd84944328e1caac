"""scripts/leaderboard_background.sh: one background sweep at a time, and ``--stop`` ends the
script, its sweep and the sweep's workers (one process group) and nothing else.

The script runs as written, from a scratch repository whose ``scripts/leaderboard_minigrid.sh``
stands in for the real one (a shell with a child, as the script has its sweep)."""

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = "scripts/leaderboard_background.sh"
STAND_IN = '#!/usr/bin/env bash\necho "stand-in started: $*"\nsleep 600 &\nwait\n'

pytestmark = pytest.mark.skipif(any(shutil.which(tool) is None for tool in ("setsid", "flock", "pgrep")),
                                reason="needs setsid and flock (util-linux) and pgrep (procps)")


def _group(group: int) -> list[str]:
    found = subprocess.run(["pgrep", "-g", str(group)], capture_output=True, text=True)
    return found.stdout.split()


def _wait(condition, seconds: float = 30.0) -> bool:
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


@pytest.fixture
def repo(tmp_path):
    repo = tmp_path / "repo"
    (repo / "scripts").mkdir(parents=True)
    shutil.copy(ROOT / SCRIPT, repo / SCRIPT)
    (repo / "scripts" / "leaderboard_minigrid.sh").write_text(STAND_IN)
    git = ["git", "-c", "user.name=test", "-c", "user.email=test@example.com", "-c", "init.defaultBranch=main"]
    for args in (["init", "-q"], ["add", "scripts"], ["commit", "-qm", "scripts"]):
        subprocess.run(git + args, cwd=repo, check=True)
    return repo


@pytest.mark.slow
def test_one_background_sweep_at_a_time_and_stop_ends_its_process_group_only(repo, tmp_path):
    env = {**os.environ, "PAGAR_BENCH_WORKTREE": str(tmp_path / "tree")}

    def script(*args):
        return subprocess.run(["bash", SCRIPT, *args], cwd=repo, env=env, capture_output=True, text=True,
                              timeout=120)

    pidfile = repo / "runs" / "leaderboard_minigrid.pid"
    # a process group on the machine that is not the sweep's, its id left in the pid file as
    # after a reboot or a crash (the kernel reuses pids): neither start nor stop may take it for the sweep
    outside = subprocess.Popen(["sleep", "600"], start_new_session=True)
    pidfile.parent.mkdir()
    pidfile.write_text(f"{outside.pid}\n")
    (repo / "runs" / "leaderboard_minigrid.lock").touch()
    group = None
    try:
        assert "no leaderboard sweep is running" in script("--stop").stdout
        started = script("--workers", "3")
        assert started.returncode == 0, started.stderr
        assert f"running from {tmp_path / 'tree'}" in started.stdout
        group = int(pidfile.read_text())
        assert group != outside.pid
        assert _wait(lambda: len(_group(group)) == 2)  # the stand-in and its child
        log = repo / "runs" / "leaderboard_minigrid.log"
        assert _wait(lambda: "stand-in started: --no-progress --workers 3" in log.read_text())

        again = script()
        assert again.returncode == 2 and f"already running (process group {group}" in again.stderr

        stopped = script("--stop")
        assert stopped.returncode == 0 and f"stopped the leaderboard sweep (process group {group})" in stopped.stdout
        assert _group(group) == [] and not pidfile.exists()
        assert outside.poll() is None  # nothing else was touched
        assert "no leaderboard sweep is running" in script("--stop").stdout

        by_hand = subprocess.Popen(["bash", str(tmp_path / "tree" / "scripts" / "leaderboard_minigrid.sh")],
                                   start_new_session=True, stdout=subprocess.DEVNULL)
        try:  # a sweep of the worktree that this script did not start: named, neither doubled nor killed
            assert _wait(lambda: len(_group(by_hand.pid)) == 2)
            refused, not_stopped = script(), script("--stop")
            assert refused.returncode == 2 and "started otherwise: stop it first" in refused.stderr
            assert not_stopped.returncode == 1 and "that this script did not start" in not_stopped.stderr
            assert by_hand.poll() is None
        finally:
            os.killpg(by_hand.pid, signal.SIGKILL)
            by_hand.wait()
    finally:
        if group is None and pidfile.exists() and pidfile.read_text().strip() != str(outside.pid):
            group = int(pidfile.read_text())
        if group is not None and _group(group):
            os.killpg(group, signal.SIGKILL)
        outside.kill()
        outside.wait()
