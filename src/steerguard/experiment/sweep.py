"""Running a sweep file: cases in chunks on a process pool or a Dask cluster, results
appended to ``results.csv`` as they finish, resumable; see :mod:`steerguard.analysis.classes`
for the files and the classes.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import shutil
from collections.abc import Callable
from concurrent.futures import (
    FIRST_COMPLETED,
    Executor,
    ProcessPoolExecutor,
    as_completed,
    wait,
)
from dataclasses import dataclass
from pathlib import Path

from ..analysis.classes import _BASE_COLS, _fmt, _read_table
from ..record.files import FolderLock, open_append, write_atomic
from ..scenario.sweepfile import Sweep, SweepError
from .run import build_controller

# --------------------------------------------------------------------- workers

_CONTROLLERS: dict = {}


def _controller(scenario, kind: str, reuse: bool):
    if not reuse:
        return build_controller(scenario, kind)
    # Everything build_controller reads: variants of one kind differ in any of these.
    key = (kind, scenario.vehicle, scenario.steering, scenario.mpc, scenario.safety,
           scenario.road, scenario.idm, scenario.identify, scenario.prediction,
           scenario.probe, scenario.validation, scenario.faults)
    if key not in _CONTROLLERS:
        _CONTROLLERS[key] = build_controller(scenario, kind)
    return _CONTROLLERS[key]


RETRY_ERRORS = (OSError, MemoryError)
"""Errors of the machine, not of the case (a log that could not be written, memory
that ran out): such a run is not recorded, and a resumed sweep runs it again."""


def _run_chunk(items: list[tuple[int, str, str, dict]], log_dir: str | None,
               reuse: bool) -> list[tuple[int, str, dict, str, bool]]:
    """Run (case, controller name, kind, scenario dict) items in this worker; returns
    (case, name, summary, error, retry) per item. A run that raises gives an empty summary
    and its error message, so one bad case does not stop a sweep; ``retry`` marks an
    error of :data:`RETRY_ERRORS` (the run is to be done again, not recorded)."""
    from ..analysis.metrics import summarize
    from ..scenario.schema import scenario_from_dict
    from .run import run_scenario

    out = []
    parsed: dict[int, tuple[dict, object]] = {}  # id(d) -> (d, scenario): a case's runs share d
    for case, name, kind, d in items:
        try:
            got = parsed.get(id(d))
            if got is None or got[0] is not d:
                got = parsed[id(d)] = (d, scenario_from_dict(d, f"case {case}"))
            sc = got[1]
            log = run_scenario(sc, kind, controller=_controller(sc, kind, reuse), name=name)
            summary = summarize(log)
            if log_dir is not None:
                log.save(Path(log_dir) / f"case{case:05d}-{name}")
            out.append((case, name, summary, "", False))
        except Exception as e:  # noqa: BLE001 - recorded in the row, the sweep goes on
            out.append((case, name, {}, f"{type(e).__name__}: {e}".replace("\n", " "),
                        isinstance(e, RETRY_ERRORS)))
    return out


_PR_SET_PDEATHSIG = 1


def _worker_init(parent: int) -> None:
    """Pool initializer: a worker ends when the sweep's process dies, however it dies
    (``kill -9`` included), instead of running its chunk on for minutes.

    On Linux the kernel sends SIGKILL on the parent's death (``prctl(PR_SET_PDEATHSIG)``);
    elsewhere, and as a second line, a daemon thread polls ``os.getppid()`` every 0.5 s.

    Parameters
    ----------
    parent : int
        The process id of the sweep's process.
    """
    import signal
    import sys
    import threading

    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    ppid = os.getppid()  # the sweep's process, or a fork server started by it

    def gone() -> bool:
        if os.getppid() != ppid:
            return True
        try:
            os.kill(parent, 0)
        except ProcessLookupError:
            return True
        except PermissionError:  # alive, owned by someone else (cannot be ours)
            return False
        return False

    if gone():  # it died before the signal was armed
        os._exit(1)

    def watch() -> None:
        import time

        while not gone():
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="steerguard-parent-watch", daemon=True).start()


# --------------------------------------------------------------------- running

@dataclass
class SweepRun:
    """What :func:`run_sweep` did."""

    out: Path
    """The output folder."""
    ran: int
    """Runs done now."""
    skipped: int
    """Runs found finished in results.csv."""
    remaining: int
    """Runs still missing (non-zero after a ``limit`` or an interruption)."""
    errors: int
    """Runs of this call that raised (recorded with their error)."""
    retry: int = 0
    """Runs of this call that failed on the machine (:data:`RETRY_ERRORS`): not recorded,
    so a resumed sweep runs them again (counted in ``remaining``)."""
    retry_error: str = ""
    """The first such failure's message."""


def _open_executor(workers: int, scheduler: str | None):
    if scheduler is not None:
        try:
            from distributed import Client
        except ImportError as e:
            raise RuntimeError("--scheduler needs the dask extra: pip install "
                               "'steerguard[dask]'") from e
        client = Client(scheduler)
        return client.get_executor(), client
    return ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                               initargs=(os.getpid(),)), None


def run_sweep(sweep: Sweep, out: str | Path, workers: int | None = None,
              scheduler: str | None = None, keep_logs: bool = False, progress: bool = True,
              limit: int | None = None, restart: bool = False, reuse_controllers: bool = True,
              on_row: Callable[[dict], None] | None = None,
              executor: Executor | None = None) -> SweepRun:
    """Run every missing (case, controller) of ``sweep`` and append its row to
    ``out/results.csv``.

    Parameters
    ----------
    sweep : Sweep
        A validated sweep.
    out : str or Path
        Output folder (created).
    workers : int, optional
        Local worker processes [-] (default: the CPU count); 1 runs in this process.
    scheduler : str, optional
        Address of a Dask scheduler (``"tcp://host:8786"``): run there instead.
    keep_logs : bool, optional
        Also save every run's log under ``out/logs``.
    progress : bool, optional
        Show a tqdm progress bar (on stderr).
    limit : int, optional
        Stop after this many runs [-] (the rest stays missing; for tests and chunked work).
    restart : bool, optional
        Clear ``out`` of another sweep's results instead of refusing.
    reuse_controllers : bool, optional
        Build each worker's controllers once per set of the parameters they are built from
        and reset them before each run (default; a controller's reset gives the runs of a
        new one: the RTI rebuilds its QP memory), instead of building one per run.
    on_row : callable, optional
        Called with every row written (in this process).
    executor : concurrent.futures.Executor, optional
        Executor to use (overrides workers and scheduler; not shut down here).

    Returns
    -------
    SweepRun
        Runs done, skipped, remaining and failed, and the output folder.

    Raises
    ------
    SweepError
        If a case is not a valid scenario, or ``out`` holds another sweep's results.
    """
    out = Path(out)
    if str(out) in ("", "."):
        raise SweepError(f"--out {str(out)!r}: expected a folder of its own for the sweep")
    if out.exists() and not out.is_dir():
        raise SweepError(f"{out}: not a folder; expected the sweep's output folder")
    out.mkdir(parents=True, exist_ok=True)
    with FolderLock(out):
        return _run_locked(sweep, out, workers, scheduler, keep_logs, progress, limit,
                           restart, reuse_controllers, on_row, executor)


def _check_results(res_path: Path, meta_path: Path, sweep: Sweep) -> tuple[list, list, int]:
    """The header, rows and good length of ``results.csv``, refusing one this sweep did
    not write (no ``sweep.json`` beside it, a link, or a header of other columns)."""
    if not os.path.lexists(res_path):
        return [], [], 0
    if res_path.is_symlink() or not res_path.is_file():
        raise SweepError(f"{res_path}: not a regular file (a link?); expected results.csv "
                         "written by `steerguard sweep`")
    if not meta_path.exists():
        raise SweepError(f"{res_path}: not written by `steerguard sweep` (no sweep.json "
                         "beside it); use another --out, or remove it")
    try:
        header, rows, good_len = _read_table(res_path)
    except (UnicodeDecodeError, ValueError) as e:
        raise SweepError(f"{res_path}: not a results table of steerguard ({e})") from None
    want = [*_BASE_COLS, *sweep.keys, "error"]
    if header and header[:len(want)] != want:
        raise SweepError(f"{res_path}: columns {', '.join(header[:len(want)])}: expected "
                         f"{', '.join(want)} (results of another sweep); use another --out")
    return header, rows, good_len


def _run_locked(sweep, out, workers, scheduler, keep_logs, progress, limit, restart,
                reuse_controllers, on_row, executor) -> SweepRun:
    res_path, meta_path = out / "results.csv", out / "sweep.json"
    digest, code = sweep.content_hash(), code_fingerprint()
    if meta_path.exists():
        try:
            old = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            old = {}
        if not isinstance(old, dict):
            old = {}
        if old.get("hash") != digest:
            if not restart:
                raise SweepError(f"{out}: holds results of a different sweep (or of an earlier "
                                 f"version of {sweep.source}); use another --out, or "
                                 "--restart to discard them")
        elif old.get("code") != code and not restart:
            raise SweepError(f"{out}: holds results of this sweep run by other steerguard "
                             f"code (fingerprint {old.get('code')}, now {code}); use another "
                             "--out, or --restart to discard them")
        if old.get("hash") != digest or old.get("code") != code:
            for p in (res_path, meta_path):
                p.unlink(missing_ok=True)
            shutil.rmtree(out / "logs", ignore_errors=True)
    header, done_rows, good_len = _check_results(res_path, meta_path, sweep)
    meta = {"hash": digest, "code": code, "name": sweep.name, "source": str(sweep.source),
            "n_cases": sweep.n_cases, "controllers": list(sweep.run_controllers),
            "keys": list(sweep.keys), "report": sweep.report,
            "variants": {v.name: {"kind": v.kind, "set": dict(v.set)}
                         for v in sweep.variants}}
    write_atomic(meta_path, json.dumps(meta, indent=1) + "\n")

    if res_path.exists() and res_path.stat().st_size != good_len:
        with res_path.open("r+b") as fh:  # drop a torn last line before appending
            fh.truncate(good_len)
    ctrls = sweep.run_controllers
    total = sweep.n_cases * len(ctrls)
    done = {(r["case"], r["controller"]) for r in done_rows
            if r.get("controller") in ctrls and isinstance(r.get("case"), int)
            and 0 <= r["case"] < sweep.n_cases}
    skipped = len(done)
    n_todo = total - skipped
    if limit is not None:
        n_todo = min(n_todo, max(0, int(limit)))
    values: dict[int, dict] = {}

    def items():
        # Cases are made and validated as they are reached (a case that is not a valid
        # scenario stops the sweep there, with the runs before it kept).
        n = 0
        for c in sweep.iter_cases(skip=lambda i: all((i, k) in done for k in ctrls)):
            values[c.case] = c.values
            for k in ctrls:
                if (c.case, k) in done:
                    continue
                if n >= n_todo:
                    return
                n += 1
                yield (c.case, k, sweep.kind(k), sweep.run_scenario(c, k))

    log_dir = None
    if keep_logs:
        logs = out / "logs"
        if logs.is_symlink() or (logs.exists() and not logs.is_dir()):
            raise SweepError(f"{logs}: not a folder; expected the folder of the kept logs "
                             "(remove it, or use another --out)")
        logs.mkdir(exist_ok=True)
        log_dir = str(logs)

    n_workers = workers or os.cpu_count() or 1
    from tqdm import tqdm

    bar = tqdm(total=n_todo, disable=not progress, unit="run", desc=sweep.name,
               dynamic_ncols=True)
    fh = open_append(res_path)
    writer_state = {"header": header or None, "pending": []}
    n_err = n_retry = ran = 0
    retry_error = ""

    def write(case: int, kind: str, summary: dict, error: str) -> None:
        row = {"case": case, "controller": kind, **values[case], "error": error, **summary}
        if writer_state["header"] is None:
            if not summary:  # no summary keys yet: hold the row until a run gives them
                writer_state["pending"].append(row)
                return
            writer_state["header"] = [*_BASE_COLS, *sweep.keys, "error",
                                      *(k for k in summary if k not in _BASE_COLS)]
            fh.write(_csv_line(writer_state["header"]))
            for r in writer_state["pending"]:
                fh.write(_csv_line([_fmt(r.get(h)) for h in writer_state["header"]]))
            writer_state["pending"].clear()
        fh.write(_csv_line([_fmt(row.get(h)) for h in writer_state["header"]]))
        fh.flush()
        if on_row is not None:
            on_row(row)

    def take(results) -> None:
        nonlocal n_err, ran, n_retry, retry_error
        for case, kind, summary, error, retry in results:
            if retry:
                n_retry += 1
                retry_error = retry_error or error
                continue
            write(case, kind, summary, error)
            n_err += bool(error)
            ran += 1
        bar.update(len(results))

    client = None
    own = executor is None and (n_workers > 1 or scheduler is not None)
    try:
        if n_todo == 0:
            pass
        elif executor is None and not own:
            for item in items():
                take(_run_chunk([item], log_dir, reuse_controllers))
        else:
            ex, futs = executor, set()
            if ex is None:
                ex, client = _open_executor(n_workers, scheduler)
            try:
                size = _chunk_size(n_todo, n_workers)
                gen = items()
                # A bounded number of chunks in flight: cases are made as workers free up.
                for chunk in _batched(gen, size):
                    futs.add(ex.submit(_run_chunk, chunk, log_dir, reuse_controllers))
                    while len(futs) >= 2 * n_workers + 2:
                        fin, futs = wait(futs, return_when=FIRST_COMPLETED)
                        for f in fin:
                            take(f.result())
                for f in as_completed(futs):
                    take(f.result())
            except BaseException:
                for f in futs:
                    f.cancel()
                raise
            finally:
                if own:
                    try:
                        ex.shutdown(wait=False, cancel_futures=True)
                    except TypeError:  # Dask's executor has no cancel_futures
                        ex.shutdown(wait=False)
    finally:
        if writer_state["pending"]:  # every run failed: write what we have
            writer_state["header"] = [*_BASE_COLS, *sweep.keys, "error"]
            fh.write(_csv_line(writer_state["header"]))
            for r in writer_state["pending"]:
                fh.write(_csv_line([_fmt(r.get(h)) for h in writer_state["header"]]))
        fh.close()
        bar.close()
        if client is not None:
            client.close()
    return SweepRun(out=out, ran=ran, skipped=skipped, remaining=total - skipped - ran,
                    errors=n_err, retry=n_retry, retry_error=retry_error)


def _chunk_size(n: int, n_workers: int) -> int:
    # Enough chunks to balance the load (4 per worker), few enough that the per-task
    # overhead (about 1.6 ms on Dask, 0.1 ms in a process pool) stays small.
    return max(1, min(32, math.ceil(n / (4 * max(1, n_workers)))))


def _batched(it, size: int):
    batch = []
    for x in it:
        batch.append(x)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


def code_fingerprint() -> str:
    """SHA-256 (first 16 hex digits) of the steerguard package's own files (its ``.py``,
    ``.toml`` and ``.dbc`` files, paths and contents): results of one version of the code
    are not resumed with another."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted(p for ext in ("py", "toml", "dbc") for p in root.rglob(f"*.{ext}")):
        h.update(f.relative_to(root).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _csv_line(fields: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(fields)
    return buf.getvalue()
