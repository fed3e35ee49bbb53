"""Batch smoothing of many sequences: every `*.csv` of a folder smoothed to
`OUT/<stem>.est.csv`, on a pool of local processes or on a running Dask distributed cluster,
and `OUT/summary.csv` saying how each file went. A worker is sent the bytes of one file and
of its scene and sends back the estimate as text, never a graph (a graph holding a
CustomFactor cannot be pickled), so workers need no shared file system and this process is
the only writer. A bad file is a row of the summary, never the end of the batch. Beside each
output, `OUT/.fgphys-batch/<stem>.json` records a fingerprint of what made it (input, scene,
model, estimator code) and a digest of the output itself: a re-run skips an output only if
both still hold, and redoes (first removing) any other, so an estimate is never stale."""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import itertools
import json
import time
from concurrent.futures import FIRST_COMPLETED, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from functools import lru_cache, partial
from importlib import metadata
from pathlib import Path
from typing import Callable, Iterable, Iterator
from urllib.parse import urlsplit

import numpy as np

import factors
import fgphys
from fgphys.errors import EstimationError, InputError, one_line, read_input_file
from fgphys.estimate.models import make_model
from fgphys.estimate.processes import checked_jobs, default_jobs, process_pool
from fgphys.estimate.smoother import smooth
from fgphys.io.atomic import write_text_atomic
from fgphys.io.estimate_csv import estimate_csv
from fgphys.io.observations import csv_text, decode_observations
from fgphys.io.scene import decode_scene

SUMMARY = "summary.csv"
SUMMARY_HEADER = ["file", "status", "error", "observations", "inliers", "seconds"]
RECORDS = ".fgphys-batch"
FINGERPRINT_FORMAT = b"fgphys-batch 1"  # change it when what a fingerprint covers changes
CONNECT_TIMEOUT_S = 5.0
# Tasks queued per worker: enough that none waits for work, few enough that a folder of
# thousands of files is never all in memory at once.
IN_FLIGHT_PER_WORKER = 2
# The numbers the estimate depends on besides the code of fgphys and factors.
LIBRARIES = ("gtsam", "numpy", "pybullet")


@dataclass(frozen=True)
class FileResult:
    """One row of the summary."""

    file: str  # name inside INPUT_DIR
    status: str  # "done", "skipped" (complete from an earlier run) or "error"
    error: str = ""  # one line, when status is "error"
    observations: int | None = None  # observed times
    inliers: int | None = None  # observed times whose observation the estimate used
    seconds: float | None = None  # the solve's wall time; skipped: that of the run that made it


@dataclass(frozen=True)
class BatchSummary:
    files: tuple[FileResult, ...]  # in order of file name
    seconds: float  # wall time of the whole batch
    workers: str  # where the work ran, in words

    def count(self, status: str) -> int:
        return sum(f.status == status for f in self.files)

    @property
    def throughput(self) -> float:
        """Files solved (done or failed, not skipped) per second of the batch."""
        solved = len(self.files) - self.count("skipped")
        return solved / self.seconds if self.seconds > 0 else 0.0

    def describe(self) -> str:
        return (f"{len(self.files)} files in {self.seconds:.1f} s: {self.count('done')} done, "
                f"{self.count('skipped')} skipped, {self.count('error')} failed; "
                f"{self.throughput:.2f} files/s on {self.workers}")


@dataclass(frozen=True)
class Task:
    """What a worker needs to smooth one file: its bytes and its scene's, not their paths."""

    file: str
    observations: bytes
    scene_source: str  # names the scene in errors
    scene: bytes
    model: str
    fingerprint: str  # of all the above and the code: kept with the output


@dataclass(frozen=True)
class Outcome:
    """What a worker sends back: the estimate's text, or the one-line reason there is none."""

    error: str
    estimate: str = ""
    observations: int | None = None
    inliers: int | None = None
    seconds: float | None = None
    code: str = ""  # the worker's code_digest()


Progress = Callable[[FileResult, int, int], None]  # (the file's result, files finished, total)


def smooth_batch(input_dir: str | Path, config: str | Path, model: str, out_dir: str | Path,
                 jobs: int | None = None, scheduler: str | None = None,
                 progress: Progress | None = None) -> BatchSummary:
    """Smooth every `*.csv` of `input_dir` with `model` into `out_dir`: on `jobs` local
    processes (default: one per core), or on the Dask scheduler at `scheduler`
    ("tcp://HOST:PORT"). A `<stem>.toml` beside an input replaces `config` for it. Raises
    InputError for a batch that cannot start; a bad file is a row of the summary."""
    if jobs is not None and scheduler is not None:
        raise InputError("give --jobs or --scheduler, not both")
    checked_jobs(jobs)
    input_dir, out_dir = Path(input_dir), Path(out_dir)
    if not input_dir.is_dir():
        raise InputError("no such folder", str(input_dir))
    inputs = sorted((p for p in input_dir.glob("*.csv") if p.is_file()
                     and not p.name.startswith(".")), key=lambda p: p.name)
    if not inputs:
        raise InputError("no *.csv files in the folder", str(input_dir))
    shared = (str(config), read_input_file(config, "a scene file"))
    scene = decode_scene(shared[1], shared[0])
    make_model(model, scene)  # fail once, not once per file
    if scene.track.objects != 1:
        raise InputError("track.objects: smooth-batch takes one ball per file; several "
                         "objects: fgphys smooth --objects", shared[0])
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("not a folder", str(out_dir))
    if out_dir.resolve() == input_dir.resolve():
        raise InputError("--out-dir must differ from INPUT_DIR (outputs there would be "
                         "read as inputs next time)", str(out_dir))
    code = code_digest()
    results: dict[str, FileResult] = {}

    def record(result: FileResult) -> None:
        results[result.file] = result
        if progress:
            progress(result, len(results), len(inputs))

    def store(task: Task, outcome: Outcome) -> None:
        if not outcome.error and outcome.code != code:
            outcome = Outcome("the worker runs other fgphys code or library versions than "
                              "this process: install the same there")
        record(_store(out_dir, task, outcome))

    with _workers(jobs, scheduler) as (run, workers):
        try:
            (out_dir / RECORDS).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot make the folder: {exc.strerror}", str(out_dir)) from None
        start = time.perf_counter()
        run(_plan(inputs, shared, model, out_dir, code, record), store)
        seconds = time.perf_counter() - start
    files = tuple(results[p.name] for p in inputs)
    write_text_atomic(out_dir / SUMMARY, csv_text(SUMMARY_HEADER, [_row(f) for f in files]))
    return BatchSummary(files, seconds, workers)


@lru_cache(maxsize=1)
def code_digest() -> str:
    """What an estimate depends on besides its inputs: the source of fgphys and factors and
    the versions of the libraries that do the arithmetic."""
    digest = hashlib.sha256()
    for package in (fgphys, factors):
        root = Path(package.__file__).parent
        for path in sorted(root.rglob("*.py")):
            digest.update(path.relative_to(root.parent).as_posix().encode() + b"\0")
            digest.update(hashlib.sha256(path.read_bytes()).digest())
    for name in LIBRARIES:
        try:
            digest.update(f"{name} {metadata.version(name)}\0".encode())
        except metadata.PackageNotFoundError:
            digest.update(f"{name} unknown\0".encode())
    return digest.hexdigest()


def solve(task: Task) -> Outcome:
    """Smooth one file; runs in a worker process."""
    start = time.perf_counter()
    observed = None
    try:
        scene = decode_scene(task.scene, task.scene_source)
        if scene.track.objects != 1:
            raise InputError("track.objects: smooth-batch takes one ball per file",
                             task.scene_source)
        obs = decode_observations(task.observations, scene, task.file)
        observed = len(np.unique(obs.t_s[obs.observed]))
        result = smooth(obs, scene, task.model, covariances=True)  # EST.csv's sd columns
        return Outcome("", estimate_csv(result), observed, int(np.sum(result.inlier == 1.0)),
                       time.perf_counter() - start, code_digest())
    except (InputError, EstimationError) as exc:
        error = str(exc)
    except Exception as exc:  # a bug of ours costs this file, not the batch
        error = one_line(f"{task.file}: internal error: {type(exc).__name__}: {exc}")
    return Outcome(error, observations=observed, seconds=time.perf_counter() - start)


def _plan(inputs: list[Path], shared: tuple[str, bytes], model: str, out_dir: Path,
          code: str, record: Callable[[FileResult], None]) -> Iterator[Task]:
    """The tasks still to do, read one at a time as workers free up; files whose output is
    complete, and files that cannot be read, are recorded on the way."""
    for path in inputs:
        try:
            raw = read_input_file(path, "a CSV file")
            own = path.with_suffix(".toml")
            scene = (own.name, read_input_file(own, "a scene file")) if own.exists() else shared
        except InputError as exc:
            _forget(out_dir, path.stem)
            record(FileResult(path.name, "error", str(exc)))
            continue
        fingerprint = _fingerprint(code, model, scene[1], raw)
        done = _complete(out_dir, path.stem, fingerprint)
        if done is not None:
            record(FileResult(path.name, "skipped", "", done.get("observations"),
                              done.get("inliers"), done.get("seconds")))
            continue
        _forget(out_dir, path.stem)  # a stale estimate must not outlive its inputs
        yield Task(path.name, raw, scene[0], scene[1], model, fingerprint)


def _fingerprint(code: str, model: str, scene: bytes, observations: bytes) -> str:
    digest = hashlib.sha256(FINGERPRINT_FORMAT)
    for part in (code.encode(), model.encode(), scene, observations):
        digest.update(len(part).to_bytes(8, "little") + part)
    return digest.hexdigest()


def _paths(out_dir: Path, stem: str) -> tuple[Path, Path]:
    return out_dir / f"{stem}.est.csv", out_dir / RECORDS / f"{stem}.json"


def _complete(out_dir: Path, stem: str, fingerprint: str) -> dict | None:
    """The record of a complete output made from exactly these inputs, or None."""
    estimate, record = _paths(out_dir, stem)
    try:
        kept = json.loads(record.read_text())
        digest = hashlib.sha256(estimate.read_bytes()).hexdigest()
    except (OSError, ValueError):
        return None
    if not isinstance(kept, dict) or kept.get("fingerprint") != fingerprint \
            or kept.get("estimate_sha256") != digest:
        return None
    return kept


def _forget(out_dir: Path, stem: str) -> None:
    estimate, record = _paths(out_dir, stem)
    record.unlink(missing_ok=True)
    estimate.unlink(missing_ok=True)


def _store(out_dir: Path, task: Task, outcome: Outcome) -> FileResult:
    """The output and then its record, each written atomically: a record always describes
    the output beside it, whatever moment a run is stopped at."""
    if outcome.error:
        return FileResult(task.file, "error", outcome.error, outcome.observations,
                          seconds=outcome.seconds)
    estimate, record = _paths(out_dir, Path(task.file).stem)
    write_text_atomic(estimate, outcome.estimate)
    kept = {"fingerprint": task.fingerprint,
            "estimate_sha256": hashlib.sha256(outcome.estimate.encode()).hexdigest(),
            "observations": outcome.observations, "inliers": outcome.inliers,
            "seconds": outcome.seconds}
    write_text_atomic(record, json.dumps(kept, indent=1) + "\n")
    return FileResult(task.file, "done", "", outcome.observations, outcome.inliers,
                      outcome.seconds)


def _row(result: FileResult) -> list[str]:
    text = lambda n: "" if n is None else str(n)
    seconds = "" if result.seconds is None else f"{result.seconds:.3f}"
    return [result.file, result.status, result.error, text(result.observations),
            text(result.inliers), seconds]


Run = Callable[[Iterable[Task], Callable[[Task, Outcome], None]], None]


@contextlib.contextmanager
def _workers(jobs: int | None, scheduler: str | None) -> Iterator[tuple[Run, str]]:
    """How to run the tasks, and where that is in words."""
    if scheduler is None:
        jobs = jobs or default_jobs()
        yield partial(_run_local, jobs=jobs), f"{jobs} local process{'es' * (jobs > 1)}"
        return
    client = _connect(scheduler)
    try:
        threads = max(sum(client.nthreads().values()), 1)
        yield (partial(_run_dask, client=client, window=IN_FLIGHT_PER_WORKER * threads),
               f"the Dask cluster at {scheduler} ({threads} worker threads)")
    finally:
        client.close()


def _connect(address: str):
    """A client of the scheduler at `address`, or an InputError within the connect timeout.
    The scheduler is first reached with a bare handshake: a Client that fails to start
    hangs and prints tracebacks as it is collected."""
    try:
        from distributed import Client
        from distributed.comm import connect
    except ImportError:
        raise InputError("--scheduler needs Dask distributed: pip install 'fgphys[cluster]'") from None
    parts = urlsplit(address)
    try:
        well_formed = parts.scheme in ("tcp", "tls") and parts.hostname and parts.port
    except ValueError:  # a port that is not a number
        well_formed = False
    if not well_formed:
        raise InputError(f"--scheduler: {address!r} is not an address tcp://HOST:PORT")

    async def handshake():
        comm = await connect(address, timeout=CONNECT_TIMEOUT_S)
        await comm.close()

    try:
        asyncio.run(handshake())
    except OSError as exc:  # refused or timed out
        raise InputError(f"--scheduler: cannot reach a Dask scheduler at {address}: "
                         f"{(str(exc).strip().splitlines() or ['no reason given'])[0]}") from None
    except Exception:  # something answered, but not in Dask's protocol
        raise InputError(f"--scheduler: what answers at {address} is not a Dask scheduler "
                         "(its handshake failed)") from None
    return Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)


def _run_local(tasks: Iterable[Task], finish: Callable[[Task, Outcome], None], jobs: int,
               work: Callable[[Task], Outcome] = solve) -> None:
    """On `jobs` fresh (spawned) processes. A process that dies (a crash in native code)
    breaks the whole pool: the files it held are then retried one at a time, so that the
    one that kills its process is named and the others still get done."""
    tasks = iter(tasks)
    while True:
        with process_pool(jobs) as pool:
            lost = _drain(pool, tasks, IN_FLIGHT_PER_WORKER * jobs, finish, work)
        if not lost:
            return
        for task in lost:
            with process_pool(1) as pool:
                if _drain(pool, iter([task]), 1, finish, work):
                    finish(task, Outcome(f"{task.file}: the worker process died while "
                                         "smoothing it (a crash in native code)"))


def _run_dask(tasks: Iterable[Task], finish: Callable[[Task, Outcome], None], client,
              window: int) -> None:
    """On the cluster; a worker that dies is Dask's to retry elsewhere, and a task that
    still fails becomes its file's error."""
    executor = client.get_executor()
    try:
        _drain(executor, iter(tasks), window, finish, solve)
    finally:
        executor.shutdown(wait=False)


def _drain(executor, tasks: Iterator[Task], window: int,
           finish: Callable[[Task, Outcome], None], work) -> list[Task]:
    """Keep `window` tasks in flight on `executor` until none are left; hand each outcome to
    `finish`. Returns the tasks lost to a broken process pool (none otherwise)."""
    in_flight: dict = {}
    lost: list[Task] = []

    def collect(futures) -> None:
        for future in futures:
            task = in_flight.pop(future)
            try:
                outcome = future.result()
            except BrokenProcessPool:
                lost.append(task)
                continue
            except Exception as exc:  # e.g. Dask gave up on a task whose workers kept dying
                outcome = Outcome(one_line(f"{task.file}: the worker failed: "
                                           f"{type(exc).__name__}: {exc}"))
            finish(task, outcome)

    while True:
        for task in itertools.islice(tasks, window - len(in_flight)):
            in_flight[executor.submit(work, task)] = task
        if not in_flight:
            return lost
        done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
        collect(done)
        if lost:  # a broken pool fails every future it still holds
            collect(wait(in_flight)[0])
            return lost
