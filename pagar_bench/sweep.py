"""Sweeps: the grid of (task, algorithm, demonstrations, seed) runs, resumable, local or on Ray.

The cells and their settings are :mod:`pagar_bench.protocol`'s (:func:`~pagar_bench.protocol.grid`);
this module runs them and keeps their results.

``pagar-bench sweep`` (and :func:`sweep`) runs every cell of the grid with
:func:`pagar_bench.training.train`, one single-threaded run per worker, and keeps the
results in a folder ``DIR``::

    DIR/runs/<cell>.json       the run record, small (no weights): *the* result, committable
    DIR/artifacts/<cell>/      learner/ and reward/ of the run (``--no-artifacts``: none)
    DIR/partial/<cell>/        a run in progress: its checkpoints (removed once its record lands)
    DIR/failures/<cell>.json   the error of a run that failed (it is retried by the next start)
    DIR/corrupt/               damaged records, moved aside (never deleted) and re-run
    DIR/.sweep.lock            held by the sweep writing to DIR

``<cell>`` is :func:`pagar_bench.records.cell_name`, e.g.
``DoorKey-6x6-v0__pagar-gail__10demos__seed3``: deterministic, so a restarted sweep knows
what is done by looking.

Why it works as it does (one writer, the record as commit point, resuming, backends): ``docs/sweeps.md``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from pagar_bench.errors import CorruptFileError, DivergedError, PagarBenchError
from pagar_bench.files import atomic_dir, exclusive_lock, load_json_limited, write_json_atomic
from pagar_bench.protocol import Cell, SweepConfig, describe_diff, grid, learner_diff, record_diff
from pagar_bench.publish import publish
from pagar_bench.records import InvalidRunError, load_run, record_cell_name, validate_run
from pagar_bench.store import is_published


@dataclass
class SweepReport:
    """What a call of :func:`sweep` found and did."""

    total: int
    already_done: int
    completed: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    quarantined: list[str] = field(default_factory=list)
    wall_time_s: float = 0.0

    @property
    def missing(self) -> int:
        return self.total - self.already_done - len(self.completed)


# ------------------------------------------------------------------ what is in the folder

def _stale_checkpoint(workdir: Path, wanted: Any) -> dict[str, tuple[Any, Any]]:
    """The learner settings on which a killed run's checkpoint in ``workdir`` differs from
    what ``wanted`` would train with now (see :func:`learner_diff`); empty when it has no
    readable checkpoint (resuming one that cannot be read already starts over)."""
    try:
        saved = load_json_limited(workdir / "checkpoint" / "learner" / "learner.json")
    except (OSError, PagarBenchError, ValueError):
        return {}
    config = saved.get("config") if isinstance(saved, dict) else None
    return learner_diff({"learner_config": config}, wanted) if isinstance(config, dict) else {}


class SettingsConflictError(PagarBenchError):
    """Finished records of a folder made with other settings than the cells asked for:
    ``found`` says which, the message adds what a sweep can do about it."""

    def __init__(self, found: str, advice: str):
        super().__init__(f"{found}; {advice}")
        self.found = found


def _quarantine(root: Path, path: Path) -> Path:
    target_dir = root / "corrupt"
    target_dir.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    target = target_dir / f"{path.stem}.{stamp}.json"
    k = 1
    while target.exists():
        k += 1
        target = target_dir / f"{path.stem}.{stamp}-{k}.json"
    os.replace(path, target)
    return target


def plan(root: str | os.PathLike, cells: Sequence[Cell], log: Callable[[str], None] = print, *, move: bool = True
         ) -> tuple[list[Cell], list[Cell], list[str]]:
    """Split ``cells`` into (to run, done) by what ``root/runs`` holds; move damaged records
    to ``root/corrupt`` (unless ``move`` is false; their cells are the third list). Raises
    if a valid record of a cell was made with other settings: it is a finished run, and a
    sweep never overwrites one."""
    root = Path(root)
    todo, done, quarantined, conflicts = [], [], [], []
    for cell in cells:
        path = root / "runs" / f"{cell.name}.json"
        if not path.exists() and not path.is_symlink():
            todo.append(cell)
            continue
        try:
            if not path.is_file() or path.is_symlink():
                raise CorruptFileError(f"{path}: not a regular file")
            record = load_run(path)
            if record_cell_name(record) != cell.name:
                raise CorruptFileError(f"{path}: holds the run {record_cell_name(record)}")
        except PagarBenchError as e:
            if move:
                log(f"damaged result, moved to {_quarantine(root, path)} and queued again: {e}")
            quarantined.append(cell.name)
            todo.append(cell)
            continue
        diff = record_diff(record, cell.run)
        if diff:
            conflicts.append((path, diff))
        else:
            done.append(cell)
    if conflicts:
        path, diff = conflicts[0]
        raise SettingsConflictError(
            f"{len(conflicts)} finished run(s) in {root / 'runs'} were made with other settings, e.g. {path.name}: "
            f"{describe_diff(diff)}",
            "they are kept: sweep into another --results folder, or with the settings they were made with")
    return todo, done, quarantined


@contextlib.contextmanager
def sweep_lock(root: Path) -> Iterator[None]:
    with exclusive_lock(root / ".sweep.lock", f"another sweep (pid {{pid}}) is writing to {root}; wait for it "
                        "to end, or sweep into another --results folder"):
        yield


def _clean_leftovers(root: Path) -> None:
    """Remove what interrupted atomic writes leave (hidden ``.*.tmp`` / ``.*.old`` entries)."""
    for sub in ("runs", "artifacts", "failures"):
        folder = root / sub
        if not folder.is_dir():
            continue
        for entry in folder.iterdir():
            if entry.name.startswith(".") and entry.name.endswith((".tmp", ".old")):
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry, ignore_errors=True)
                else:
                    entry.unlink(missing_ok=True)


_GITIGNORE = "# written by pagar-bench sweep: runs/*.json are the results; the rest stays local\n" \
             "artifacts/\npartial/\nfailures/\ncorrupt/\n.sweep.lock\n"


# ---------------------------------------------------------------------------------- the job

def _train_in(config: Any, workdir: Path) -> dict[str, Any]:
    from pagar_bench.training import train

    record = train(config, workdir, tensorboard=False, resume=True)  # a fresh folder: a fresh run
    record.pop("_learner", None)
    return record


def _finish(record: dict[str, Any], workdir: Path, artifacts: bool, transfer: bool) -> dict[str, Any]:
    """The job's result for a trained run: with ``transfer`` its record with the transfer
    metric (measured on the reward the run saved in ``workdir``), with ``artifacts`` the files
    of its ``learner/`` and ``reward/``. A failed measurement raises here, after training: the
    trained run stays in ``workdir`` and the next attempt measures it without training again."""
    if transfer:  # before the record lands: the record is the commit point
        from pagar_bench.transfer import entry_for, measure

        if entry_for(record) is None:
            record = validate_run({**record, "transfer": [*record.get("transfer", []), measure(record, workdir / "reward")]},
                                  what=f"the record of {record_cell_name(record)} with its transfer measurement")
    files = {}
    if artifacts:
        files = {str(p.relative_to(workdir)): p.read_bytes()
                 for sub in ("learner", "reward") for p in sorted((workdir / sub).rglob("*")) if p.is_file()}
    return {"record": record, "files": files}


def run_cell(run: dict[str, Any], artifacts: bool = True, workdir: str | None = None,
             transfer: bool = False) -> dict[str, Any]:
    """Execute one run (a :class:`RunConfig` as a dict); return its record and, with
    ``artifacts``, the files of its ``learner/`` and ``reward/`` as bytes.

    With ``workdir`` the run trains there and resumes from a checkpoint a killed attempt
    left (a checkpoint that cannot be resumed is discarded; a finished run is not trained
    again); without, in a temporary folder. With ``transfer`` a fresh agent then trains on
    the run's saved reward (:func:`pagar_bench.transfer.measure`) and the record carries the
    result. The record and artifacts are returned, not kept: they are the caller's to write.
    """
    from pagar_bench.training import RunConfig

    config = RunConfig(**run)
    if workdir is None:
        with tempfile.TemporaryDirectory(prefix="pagar-bench-run-") as tmp:
            return _finish(_train_in(config, Path(tmp)), Path(tmp), artifacts, transfer)
    folder = Path(workdir)
    record = None
    if folder.is_dir() and any(folder.iterdir()):
        try:
            record = _train_in(config, folder)
        except DivergedError:
            raise
        except PagarBenchError:
            shutil.rmtree(folder)  # not resumable: start over
    if record is None:
        folder.mkdir(parents=True, exist_ok=True)
        record = _train_in(config, folder)
    return _finish(record, folder, artifacts, transfer)


def _commit(root: Path, cell: Cell, result: dict[str, Any], keep_artifacts: bool) -> None:
    record = validate_run(result["record"], what=f"the record returned for {cell.name}")
    if record_cell_name(record) != cell.name:
        raise InvalidRunError(f"the run returned for {cell.name} is {record_cell_name(record)}")
    files = result.get("files") or {}
    if keep_artifacts and files:
        with atomic_dir(root / "artifacts" / cell.name) as tmp:
            for rel, data in sorted(files.items()):
                target = (tmp / rel).resolve()
                if tmp.resolve() not in target.parents:
                    raise InvalidRunError(f"artifact path {rel!r} of {cell.name} leaves its folder")
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(data)
    write_json_atomic(root / "runs" / f"{cell.name}.json", record, indent=1)  # the commit point
    (root / "failures" / f"{cell.name}.json").unlink(missing_ok=True)
    shutil.rmtree(root / "partial" / cell.name, ignore_errors=True)


def _record_failure(root: Path, cell: Cell, message: str, details: str, attempts: int) -> None:
    write_json_atomic(root / "failures" / f"{cell.name}.json",
                      {"cell": cell.name, "error": message, "details": details, "attempts": attempts,
                       "run": dataclasses.asdict(cell.run)})


# ------------------------------------------------------------------------------ backends

def _die_with_parent(parent_pid: int) -> None:
    """Ask Linux to SIGKILL this process when its parent dies (no-op elsewhere)."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(1)


def _worker_main(conn: Any, parent_pid: int, job: Callable[..., Any], args: tuple) -> None:
    _die_with_parent(parent_pid)
    try:
        result = job(*args)
        conn.send(("ok", result, ""))
    except BaseException as e:  # noqa: BLE001  (everything goes back to the driver as text)
        conn.send(("error", f"{type(e).__name__}: {e}", traceback.format_exc()))
    finally:
        conn.close()


class LocalBackend:
    """At most ``workers`` spawned processes, one per run, each reporting through a pipe."""

    retries_dead_workers = True

    def __init__(self, workers: int):
        import multiprocessing

        self.ctx = multiprocessing.get_context("spawn")
        self.workers = workers
        self.active: dict[str, tuple[Any, Any]] = {}
        # one thread per worker: inherited by the spawned interpreters before torch loads
        for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            os.environ.setdefault(var, "1")

    def capacity(self) -> int:
        return self.workers - len(self.active)

    def submit(self, key: str, job: Callable[..., Any], args: tuple) -> None:
        recv, send = self.ctx.Pipe(duplex=False)
        proc = self.ctx.Process(target=_worker_main, args=(send, os.getpid(), job, args),
                                name=f"pagar-bench-{key}", daemon=True)
        proc.start()
        send.close()
        self.active[key] = (proc, recv)

    def wait(self, timeout: float) -> list[tuple[str, str, Any, str]]:
        from multiprocessing.connection import wait

        if not self.active:
            return []
        handles = {}
        for key, (proc, recv) in self.active.items():
            handles[recv] = key
            handles[proc.sentinel] = key
        ready = {handles[h] for h in wait(list(handles), timeout)}
        out = []
        for key in sorted(ready):
            proc, recv = self.active.pop(key)
            message = None
            try:
                if recv.poll():
                    message = recv.recv()
            except (EOFError, OSError):
                message = None
            recv.close()
            proc.join(timeout=60)
            if proc.is_alive():
                proc.kill()
                proc.join()
            if message is None:
                code = proc.exitcode
                why = f"killed by signal {-code}" if code is not None and code < 0 else f"exited with code {code}"
                out.append((key, "died", None, f"the worker process {why} before returning a result"))
            else:
                out.append((key, *message))
        return out

    def shutdown(self) -> None:
        for proc, recv in self.active.values():
            proc.kill()
        for proc, recv in self.active.values():
            proc.join()
            recv.close()
        self.active.clear()


class _RayBackend:
    """The same job as Ray tasks (one CPU each); Ray itself retries tasks whose worker died."""

    retries_dead_workers = False

    def __init__(self, workers: int | None, address: str | None, retries: int):
        try:
            import ray
        except ImportError:
            raise PagarBenchError("--backend ray needs Ray: pip install 'pagar-bench[ray]'") from None
        self.ray = ray
        self.owns = not ray.is_initialized()
        if self.owns:
            kwargs: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False)
            if address:
                kwargs["address"] = address
            else:  # a local instance: as many CPUs as workers, a small object store (records are small)
                kwargs.update(num_cpus=workers or cores(), object_store_memory=200 * 2**20)
            ray.init(**kwargs)
        self.workers = workers or max(int(ray.cluster_resources().get("CPU", 1)), 1)
        self.retries = retries
        self.remote: dict[Callable[..., Any], Any] = {}
        self.active: dict[Any, str] = {}

    def capacity(self) -> int:
        return self.workers - len(self.active)

    def submit(self, key: str, job: Callable[..., Any], args: tuple) -> None:
        if job not in self.remote:
            self.remote[job] = self.ray.remote(num_cpus=1, max_retries=self.retries)(job)
        self.active[self.remote[job].remote(*args)] = key

    def wait(self, timeout: float) -> list[tuple[str, str, Any, str]]:
        if not self.active:
            return []
        ready, _ = self.ray.wait(list(self.active), num_returns=len(self.active), timeout=timeout)
        out = []
        for ref in ready:
            key = self.active.pop(ref)
            try:
                out.append((key, "ok", self.ray.get(ref), ""))
            except self.ray.exceptions.RayTaskError as e:
                cause = e.cause if getattr(e, "cause", None) is not None else e
                out.append((key, "error", f"{type(cause).__name__}: {cause}".split("\n")[0], str(e)))
            except self.ray.exceptions.RayError as e:
                out.append((key, "died", None, f"{type(e).__name__}: {e}".split("\n")[0]))
        return out

    def shutdown(self) -> None:
        for ref in list(self.active):
            with contextlib.suppress(Exception):
                self.ray.cancel(ref, force=True)
        self.active.clear()
        if self.owns:
            self.ray.shutdown()


# ------------------------------------------------------------------------------- the driver

def cores() -> int:
    """The cores this process may use (the affinity mask, which containers narrow), else the count."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:
        return os.cpu_count() or 1


def duration(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else (f"{m}m{s:02d}s" if m else f"{s}s")


def _publish_now(root: Path, out: str, say: Callable[[str], None]) -> None:
    """Publish the sweep's finished runs into ``out`` now, so that a record is on the
    leaderboard (to be committed) as soon as it lands; a failure to publish is said, and the
    sweep goes on (its records are safe in ``root/runs`` either way). Publishing waits for a
    publish or submit by hand into ``out`` to finish (their lock), and says so."""
    try:
        publish(root, out, warn=say)
    except (PagarBenchError, OSError, ValueError) as e:
        say(f"publish into {out} failed ({e}); the runs are in {root / 'runs'}")


def _is_published(root: Path, out: str) -> bool:
    try:
        return is_published(root, out)
    except (PagarBenchError, OSError, ValueError):
        return False  # publishing will say what is wrong


def eta_seconds(durations: Sequence[float], running_elapsed: Sequence[float], left: int, workers: int) -> float | None:
    """Time to the end: the mean run time so far spread over the workers (None before any run ended)."""
    if not durations:
        return None
    mean = sum(durations) / len(durations)
    work = sum(max(mean - e, 0.0) for e in running_elapsed) + left * mean
    return work / max(min(workers, left + len(running_elapsed)), 1)


class Say:
    """Where a driver's messages go: to ``log`` where one is given, else above its progress
    bar (``bar``, once there is one), else to stdout."""

    def __init__(self, log: Callable[[str], None] | None = None):
        self.log, self.bar = log, None

    def __call__(self, message: str) -> None:
        if self.log is not None:
            self.log(message)
        elif self.bar is not None:
            self.bar.write(message)
        else:
            print(message, flush=True)


def drive(backend: Any, pending: deque, launch: Callable[[Any], str],
          land: Callable[[str, str, Any, str, float], str], bar: Any) -> None:
    """Run the jobs of ``pending`` on ``backend`` (:class:`LocalBackend` or Ray's) until every
    one has landed, keeping it full: ``launch(item)`` submits one and returns its key;
    ``land(key, status, payload, details, seconds)`` takes its result (status ``"ok"``,
    ``"error"`` or ``"died"``) and says ``"ok"``, ``"failed"`` or ``"retry"`` (having put it
    back into ``pending``). ``bar`` (tqdm) counts the jobs landed and shows those running and
    left, the failures and an ETA from the mean time of those that landed ok. The backend is
    shut down and the bar closed at the end, or when anything (a KeyboardInterrupt) stops it."""
    started: dict[str, float] = {}
    durations: list[float] = []
    failed = 0
    try:
        while pending or started:
            while pending and backend.capacity() > 0:
                started[launch(pending.popleft())] = time.time()
            finished = 0
            for key, status, payload, details in backend.wait(timeout=1.0):
                seconds = time.time() - started.pop(key)
                outcome = land(key, status, payload, details, seconds)
                if outcome == "retry":
                    continue
                if outcome == "ok":
                    durations.append(seconds)
                else:
                    failed += 1
                finished += 1
            now = time.time()
            eta = eta_seconds(durations, [now - t for t in started.values()], len(pending), backend.workers)
            more = f", {failed} failed" if failed else ""
            bar.set_postfix_str(f"{len(started)} running, {len(pending)} left{more}, "
                                f"ETA {'?' if eta is None else duration(eta)}", refresh=not finished)
            if finished:
                bar.update(finished)
    finally:
        backend.shutdown()
        bar.close()


def sweep(config: SweepConfig, *, progress: bool = True, log: Callable[[str], None] | None = None,
          job: Callable[..., Any] = run_cell) -> SweepReport:
    """Run every missing cell of ``config``'s grid into ``config.results``; see the module doc.

    ``job(run_dict, artifacts) -> {"record": ..., "files": ...}`` executes one cell (must
    be importable by name for the spawned workers); tests replace it.
    """
    from tqdm import tqdm

    if config.transfer and job is not run_cell:
        raise PagarBenchError("transfer is measured by the sweep's own job (run_cell); a custom job measures "
                              "nothing: run `pagar-bench transfer` on its results instead")
    start = time.time()
    cells = grid(config)
    by_name = {c.name: c for c in cells}
    root = Path(config.results)
    say = Say(log)

    with sweep_lock(root):
        _clean_leftovers(root)
        if not (root / ".gitignore").exists():
            (root / ".gitignore").write_text(_GITIGNORE)
        todo, done, quarantined = plan(root, cells, say)
        for cell in done:  # a sweep killed between a record and its cleanup
            shutil.rmtree(root / "partial" / cell.name, ignore_errors=True)
        report = SweepReport(total=len(cells), already_done=len(done), quarantined=quarantined)
        if config.publish_to and done and not _is_published(root, config.publish_to):
            say(f"{config.publish_to} does not show every finished run yet (a publish was stopped); publish it now")
            _publish_now(root, config.publish_to, say)
        if not todo:
            say(f"all {len(cells)} runs of the sweep are in {root / 'runs'}; nothing to do")
            return report
        workers = max(1, min(config.workers or cores(), len(todo)))
        say(f"{len(cells)} runs in the grid: {len(done)} done, {len(todo)} to run, {workers} at a time "
            f"({config.backend} backend) -> {root / 'runs'}")
        backend = _RayBackend(workers if config.workers else None, config.ray_address, config.retries) \
            if config.backend == "ray" else LocalBackend(workers)
        shared_disk = config.backend == "local" or not config.ray_address
        pending = deque(todo)
        attempts: dict[str, int] = {}
        say.bar = bar = tqdm(total=len(cells), initial=len(done), unit="run", desc="sweep", disable=not progress,
                             dynamic_ncols=True, file=sys.stderr,
                             bar_format="{desc} |{bar}| {n}/{total} runs done{postfix}")

        def launch(cell: Cell) -> str:
            attempts[cell.name] = attempts.get(cell.name, 0) + 1
            args: tuple = (dataclasses.asdict(cell.run), config.artifacts)
            if job is run_cell:  # the sweep's own job: where it trains, and whether it measures transfer
                workdir = None
                if shared_disk:
                    folder = root / "partial" / cell.name
                    stale = _stale_checkpoint(folder, cell.run)
                    if stale:
                        # its record would be refused by the next plan(): start over
                        say(f"discard the checkpoint of {cell.name}, made with other settings "
                            f"({describe_diff(stale)}); start over")
                        shutil.rmtree(folder, ignore_errors=True)
                    if (folder / "checkpoint").is_dir():
                        say(f"resume {cell.name} from its last checkpoint")
                    workdir = str(folder.resolve())
                args += (workdir, config.transfer)
            backend.submit(cell.name, job, args)
            return cell.name

        def land(name: str, status: str, payload: Any, details: str, seconds: float) -> str:
            cell = by_name[name]
            if status == "ok":
                try:
                    _commit(root, cell, payload, config.artifacts)
                except InvalidRunError as e:
                    status, payload, details = "error", str(e), ""
            if status == "ok":
                report.completed.append(name)
                record = payload["record"]
                final = record["final"]
                # a resumed run: this sweep's share of it, then the wall time its record counts (work
                # lost after the last checkpoint of an interrupted sweep is in neither)
                whole = f" ({duration(record['wall_time_s'])} recorded in all, resumed)" \
                    if record.get("resumes") and "wall_time_s" in record else ""
                say(f"done   {name}: success {final['success_rate']:.2f}"
                    f"{' (acceptable)' if final['acceptable'] else ''}, {duration(seconds)}{whole}")
                if config.publish_to:
                    _publish_now(root, config.publish_to, say)
                return "ok"
            if status == "died" and backend.retries_dead_workers and attempts[name] <= config.retries:
                say(f"retry  {name}: {details}")
                pending.appendleft(cell)
                return "retry"
            message = payload if status == "error" else details
            _record_failure(root, cell, message, details, attempts[name])
            report.failed[name] = message
            say(f"FAILED {name}: {message}")
            return "failed"

        drive(backend, pending, launch, land, bar)
    report.wall_time_s = round(time.time() - start, 2)
    return report
