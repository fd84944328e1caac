# Sourced by scripts/demo.sh and scripts/test.sh: create .venv if needed and install
# pagar-bench into it. torch==2.13.0 goes in FIRST and pinned: on these machines that is a
# local CPU build, while an unpinned torch would pull a multi-GB CUDA build.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${PAGAR_BENCH_VENV:-$ROOT/.venv}"
PY="${PYTHON:-python3}"
if [ ! -x "$VENV/bin/python" ]; then
    echo "[pagar-bench] creating $VENV" >&2
    "$PY" -m venv "$VENV"
fi
# Re-install only when the dependency list changed (stamp = hash of pyproject.toml).
STAMP="$VENV/.pagar-bench-installed"
WANT="$(sha256sum "$ROOT/pyproject.toml" | cut -d' ' -f1)"
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$WANT" ]; then
    echo "[pagar-bench] installing dependencies into $VENV (a few minutes the first time)" >&2
    # pip's own exit status is what counts (pipefail); the grep only drops a noisy warning
    pip_install() { "$VENV/bin/python" -m pip install --quiet "$@" 2>&1 | { grep -v "^WARNING: Location" >&2 || true; }; }
    pip_install --upgrade pip || echo "[pagar-bench] could not upgrade pip; going on with $("$VENV/bin/python" -m pip --version)" >&2
    pip_install "torch==2.13.0" && "$VENV/bin/python" -c "import torch" \
        || { echo "[pagar-bench] torch 2.13.0 failed to install" >&2; exit 1; }
    pip_install -e "$ROOT[test]" || { echo "[pagar-bench] pip install -e '.[test]' failed" >&2; exit 1; }
    # the package and every test dependency import, or the stamp is not written and the next run retries
    "$VENV/bin/python" -c "import pagar_bench, pytest, xdist, hypothesis, ray, selenium" \
        || { echo "[pagar-bench] install incomplete: an import failed" >&2; exit 1; }
    echo "$WANT" > "$STAMP"
fi
export PATH="$VENV/bin:$PATH"
# One torch/BLAS thread per process: runs are parallelised across processes instead.
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"

# The leaderboard page test (tests/test_leaderboard_page.py) drives Debian's chromium through
# selenium, and skips, saying why, where the browser is missing (under CI=true it fails
# instead). CI (CI=true, root) installs it with apt; elsewhere PAGAR_BENCH_BROWSER=1
# scripts/test.sh does the same.
ensure_browser() {
    if command -v chromedriver >/dev/null 2>&1 && { command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; }; then
        return 0
    fi
    if [ "${CI:-}" != "true" ] && [ "${PAGAR_BENCH_BROWSER:-0}" != "1" ]; then
        return 0
    fi
    if [ "$(id -u)" != "0" ] || ! command -v apt-get >/dev/null 2>&1; then
        echo "[pagar-bench] no chromium and no root apt-get to install it: the page test will skip (fail under CI=true)" >&2
        return 0
    fi
    echo "[pagar-bench] installing chromium and chromium-driver (apt) for the leaderboard page test" >&2
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver; } >/dev/null 2>&1 \
        || echo "[pagar-bench] could not install chromium: the page test will skip (fail under CI=true)" >&2
}
