"""The stage runner: map a stage over work items (the takes of a session, the
sequences of a folder) with a local process pool.

For every item the runner

- skips it when it is up to date: a stamp records the hashes of its inputs,
  the configuration, the stage's version and the hashes of its outputs, and
  all of them still match;
- otherwise runs it; the stage writes its outputs atomically (temp file and
  rename, :mod:`core.atomic_io`), and the runner then writes the stamp,
  also atomically. A run killed part-way leaves finished items stamped and
  the unfinished one unstamped, so the next run resumes where it stopped;
- records provenance (inputs' hashes, config, code version, outputs' hashes,
  time taken) in the stamp, ``<output folder>/.forcekit/<stage>/<item>.json``.

A failing item does not stop the others; the runner raises one
:class:`~core.errors.StageError` naming every failed item at the end.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import logging
import os
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from core.atomic_io import atomic_write_json
from core.config import RunOptions, to_dict
from core.errors import ConfigError, ForcekitError, StageError
from core.hashing import sha256_file, sha256_json
from core.provenance import code_version
from core.stage import Stage, WorkItem

log = logging.getLogger(__name__)


@dataclass
class RunReport:
    """What a run did: item ids that ran, were skipped, or failed (with reasons)."""

    stage: str
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    outputs: list[Path] = field(default_factory=list)
    seconds: float = 0.0
    errors: dict[str, BaseException] = field(default_factory=dict, repr=False)
    """The exception each failed item raised (where the executor returned it)."""

    def summary(self) -> str:
        return (f"{self.stage}: {len(self.ran)} ran, {len(self.skipped)} up to date, "
                f"{len(self.failed)} failed in {self.seconds:.1f} s")


def _file_record(path: Path, previous: dict[str, Any] | None) -> dict[str, Any]:
    st = path.stat()
    same = previous and (previous.get("size"), previous.get("mtime_ns")) == (st.st_size,
                                                                              st.st_mtime_ns)
    if same:
        return previous
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": sha256_file(path)}


def _load_stamp(path: Path) -> dict[str, Any] | None:
    import json

    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, ValueError):
        return None


def _key(path: Path | str) -> str:
    """A file's key in a stamp: its absolute path, so that ``data/x`` and
    ``/work/data/x`` (the same file named from the same folder) are the same input."""
    return str(Path(path).absolute())


def _same_hashes(records: dict[str, Any], paths: Sequence[Path]) -> bool:
    records = {_key(k): v for k, v in records.items()}  # stamps written with relative keys
    if set(records) != {_key(p) for p in paths}:
        return False
    for p in paths:
        if not p.exists():
            return False
        rec = records[_key(p)]
        if _file_record(p, rec)["sha256"] != rec["sha256"]:
            return False
    return True


def is_up_to_date(stage: Stage, item: WorkItem, config_hash: str | set[str]) -> bool:
    """Whether ``item``'s stamp matches its inputs, config, stage version and outputs.

    config_hash : the config's hash (:func:`config_hash_of`), or a set of hashes any
        of which is accepted (:func:`accepted_hashes`)"""
    stamp = _load_stamp(item.stamp_path(stage.name))
    if not stamp or stamp.get("stage_version") != stage.version:
        return False
    accepted = {config_hash} if isinstance(config_hash, str) else set(config_hash)
    if stamp.get("config_hash") not in accepted or stamp.get("params") != _jsonable(item.params):
        return False
    return _same_hashes(stamp.get("inputs", {}), item.inputs) and _same_hashes(
        stamp.get("outputs", {}), item.outputs)


def _jsonable(obj: Any) -> Any:
    import json

    return json.loads(json.dumps(obj, default=str, sort_keys=True))


def _config_dict(config: Any, only_output_fields: bool = False,
                 absolute: bool = False) -> dict[str, Any]:
    if dataclasses.is_dataclass(config):
        return to_dict(config, only_output_fields, absolute_paths=absolute)
    return dict(config or {})


def _execute(stage: Stage, item: WorkItem, config: Any) -> float:
    start = time.perf_counter()
    stage.process(item, config)
    missing = [str(p) for p in item.outputs if not p.exists()]
    if missing:
        raise StageError(stage.name, item.id, f"did not write its declared outputs {missing}")
    return time.perf_counter() - start


def _write_stamp(stage: Stage, item: WorkItem, config: Any, config_hash: str,
                 seconds: float) -> None:
    previous = _load_stamp(item.stamp_path(stage.name)) or {}
    old_in = {_key(k): v for k, v in previous.get("inputs", {}).items()}
    old_out = {_key(k): v for k, v in previous.get("outputs", {}).items()}
    atomic_write_json(item.stamp_path(stage.name), {
        "stage": stage.name,
        "stage_version": stage.version,
        "item": item.id,
        "params": _jsonable(item.params),
        "config": _jsonable(_config_dict(config)),
        "config_hash": config_hash,
        "code_version": code_version(),
        "inputs": {_key(p): _file_record(p, old_in.get(_key(p))) for p in item.inputs},
        "outputs": {_key(p): _file_record(p, old_out.get(_key(p))) for p in item.outputs},
        "seconds": round(seconds, 4),
        "finished": datetime.now(UTC).isoformat(timespec="seconds"),
    })


def config_hash_of(config: Any) -> str:
    """Hash of the config fields that can change outputs (not workers, progress, ...),
    its paths made absolute (``--data data/x`` and ``--data $PWD/data/x`` are one
    config)."""
    return sha256_json(_config_dict(config, only_output_fields=True, absolute=True))


def accepted_hashes(config: Any) -> set[str]:
    """The config hashes a stamp may hold and still be current: :func:`config_hash_of`'s
    and that of the same fields with the paths as given (the hash of stamps written
    before paths were made absolute)."""
    return {config_hash_of(config), sha256_json(_config_dict(config, only_output_fields=True))}


EXECUTORS = ("local", "ray")


def _workers(workers: int) -> int:
    """``workers`` as the local pool's size: 0 is one per CPU; a negative count is refused."""
    if workers < 0:
        raise ConfigError(f"workers {workers}: expected 0 (one per CPU) or more")
    return workers or os.cpu_count() or 1


def process_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A local pool of ``workers`` processes (0: one per CPU) as :func:`run_stage` makes
    one, each process limited to its share of the CPUs' threads. Pass it to several
    :func:`run_stage` calls (``pool=``) to run their stages on the same processes: a
    chain of stages then starts the processes and imports their libraries once, not once
    per stage. Its processes start with the first stage that uses it (none starts for
    stages that run in this process). The caller shuts it down
    (``with process_pool(n) as pool:``)."""
    workers = _workers(workers)
    threads = max(1, (os.cpu_count() or 1) // workers)
    return cf.ProcessPoolExecutor(max_workers=workers, initializer=_limit_threads,
                                  initargs=(threads,))


def run_stage(stage: Stage, config: Any, *, run: RunOptions | None = None,
              on_item: Callable[[str, str], None] | None = None,
              retries: int = 2, pool: cf.ProcessPoolExecutor | None = None) -> RunReport:
    """Run ``stage`` over its planned items; see the module docstring.

    run : how to run (default: the config's ``run`` field, else :class:`RunOptions`'s
        defaults): ``workers`` processes in the local pool (1: in this process; 0: one
        per CPU, ``os.cpu_count()``; with Ray,
        the CPUs of the local instance it starts, ignored when joining a cluster),
        ``executor`` ``local`` or ``ray``, ``rerun`` items even when up to date,
        ``progress`` bar
    on_item : called with (item id, "ran" | "skipped" | "failed") as items finish
    retries : Ray only: times a task is retried after its worker died or it raised OSError
    pool : the local executor's processes (:func:`process_pool`), shared with other
        stages; used where the stage would start a pool of its own (more than one item
        to run and more than one worker), and left running
    """
    run = run or getattr(config, "run", None) or RunOptions()
    workers, force, progress, executor = run.workers, run.rerun, run.progress, run.executor
    workers = _workers(workers)
    if executor not in EXECUTORS:
        raise ConfigError(f"executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    from core.progress import bar as progress_bar

    start = time.perf_counter()
    items = stage.plan(config)
    ids = [it.id for it in items]
    if len(set(ids)) != len(ids):
        raise ForcekitError(f"stage '{stage.name}' planned duplicate item ids")
    chash = config_hash_of(config)
    accepted = accepted_hashes(config)
    report = RunReport(stage.name)
    todo = []
    for it in items:
        missing = [str(p) for p in it.inputs if not p.exists()]
        if missing:
            report.failed[it.id] = f"missing input(s) {missing}"
        elif not force and is_up_to_date(stage, it, accepted):
            report.skipped.append(it.id)
            report.outputs += it.outputs
        else:
            todo.append(it)
    log.info("%s: %d item(s), %d up to date, %d to run (%s, %d worker(s))", stage.name,
             len(items), len(report.skipped), len(todo), executor, workers)
    bar = progress_bar(total=len(items), desc=stage.name, unit="item", disable=not progress,
               initial=len(report.skipped) + len(report.failed))

    def finish(it: WorkItem, seconds: float | None, error: str | None,
               exc: BaseException | None = None) -> None:
        if exc is not None:
            report.errors[it.id] = exc
        if error is None:
            log.debug("%s: %s done in %.2f s", stage.name, it.id, seconds or 0.0)
        else:
            log.warning("%s: %s failed: %s", stage.name, it.id, error.splitlines()[0])
        if error is None:
            _write_stamp(stage, it, config, chash, seconds or 0.0)
            report.ran.append(it.id)
            report.outputs += it.outputs
        else:
            report.failed[it.id] = error
        if on_item:
            on_item(it.id, "ran" if error is None else "failed")
        bar.update(1)

    def reason(exc: BaseException) -> str:
        if isinstance(exc, ForcekitError):
            return str(exc)
        return f"{type(exc).__name__}: {exc}\n" + "".join(traceback.format_tb(exc.__traceback__))

    if executor == "ray" and todo:
        _run_ray(stage, todo, config, workers, retries, finish, reason)
    elif workers <= 1 or len(todo) <= 1:
        for it in todo:
            try:
                finish(it, _execute(stage, it, config), None)
            except Exception as exc:  # one item's failure must not stop the others
                finish(it, None, reason(exc), exc)
    else:
        def submit(to: cf.ProcessPoolExecutor) -> dict:
            return {to.submit(_execute, stage, it, config): it for it in todo}

        with contextlib.ExitStack() as stack:
            futures = None
            if pool is not None:
                try:
                    futures = submit(pool)
                except cf.BrokenExecutor:  # a process of it died before
                    log.warning("%s: the shared worker pool is broken; starting another",
                                stage.name)
            if futures is None:
                futures = submit(stack.enter_context(process_pool(workers)))
            for fut in cf.as_completed(futures):
                it = futures[fut]
                try:
                    finish(it, fut.result(), None)
                except Exception as exc:
                    finish(it, None, reason(exc), exc)
    bar.close()
    report.seconds = time.perf_counter() - start
    log.info("%s", report.summary())
    if report.failed:
        detail = "; ".join(f"{k}: {v.splitlines()[0]}" for k, v in sorted(report.failed.items()))
        err = StageError(stage.name, ",".join(sorted(report.failed)),
                         f"{len(report.failed)} of {len(items)} item(s) failed: {detail}")
        err.report = report
        raise err
    return report


def run_single(stage: Stage, config: Any, *, run: RunOptions | None = None) -> RunReport:
    """Run a stage whose plan is one item (a session, a dataset) and raise that item's
    own error when it fails (a :class:`~core.errors.ConfigError` or
    :class:`~core.errors.CaptureError` naming the file, rather than a
    :class:`~core.errors.StageError` that only quotes it)."""
    try:
        return run_stage(stage, config, run=run)
    except StageError as err:
        causes = list(getattr(err, "report", RunReport(stage.name)).errors.values())
        if len(causes) == 1 and isinstance(causes[0], ForcekitError):
            raise causes[0] from None
        raise


_THREAD_LIMIT = None


def _limit_threads(threads: int) -> None:
    """Pool worker initializer: at most ``threads`` BLAS / OpenMP threads per worker
    (the CPUs shared out among the workers). Without it every worker's OpenBLAS starts
    a thread per CPU that spin-waits between small matrix products: on 2 CPUs with 2
    workers the FORCE import spent a third of its CPU time so (22 s user for 14 s of
    work)."""
    global _THREAD_LIMIT
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(threads)  # for libraries (torch) loaded later
    from threadpoolctl import threadpool_limits

    _THREAD_LIMIT = threadpool_limits(limits=threads)  # kept: the limit lasts


def _run_ray(stage: Stage, todo: list[WorkItem], config: Any, workers: int, retries: int,
             finish: Callable, reason: Callable) -> None:
    """One Ray task per item, with the stage's declared resources (``stage.resources``:
    e.g. ``{"num_cpus": 1, "gpu_if_present": True}``; a GPU is asked for only when the
    cluster has one), retried ``retries`` times after a lost worker or an OSError. The
    stamps are written here, by the driver, as with the local executor."""
    import os

    from core.optional import require

    ray = require("ray", "the Ray executor", "forcekit[ray]")
    started = False
    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS")
        kw = {} if address else {"num_cpus": max(1, workers)}
        ray.init(address=address or None, include_dashboard=False, log_to_driver=False,
                 configure_logging=False, **kw)
        started = True
    try:
        res = dict(getattr(stage, "resources", None) or {"num_cpus": 1})
        if res.pop("gpu_if_present", False) and ray.cluster_resources().get("GPU", 0) >= 1:
            res["num_gpus"] = 1
        task = ray.remote(_execute).options(max_retries=retries, retry_exceptions=[OSError],
                                            **res)
        pending = {task.remote(stage, it, config): it for it in todo}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                it = pending.pop(ref)
                try:
                    finish(it, ray.get(ref), None)
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause if isinstance(exc.cause, BaseException) else exc
                    finish(it, None, reason(cause))
                except ray.exceptions.RayError as exc:  # worker or node lost for good
                    finish(it, None, reason(exc))
    finally:
        if started:
            ray.shutdown()
