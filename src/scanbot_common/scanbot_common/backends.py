"""Run independent jobs (``scanbot evaluate``'s episodes, PPO's rollouts) in a process pool or on
a Ray cluster.

``run_jobs(jobs, fn, workers, backend=..., ray_address=...)`` calls ``fn(job)`` once per job and
returns the summaries of the jobs that succeeded, in job order. Every job runs even when some
fail; the failures are printed afterwards and raised as one ``SystemExit``.

``with worker_pool(workers, backend, ray_address) as pool: run_jobs(..., pool=pool)`` keeps the
workers (the process pool, the Ray connection) for several calls — a training run's one call
per update — so what a worker caches in module globals (view tables) survives between calls.

Backends:

``"process"``
    ``workers <= 1``: a plain loop in this process. Otherwise a ``ProcessPoolExecutor`` (forkserver
    start method) with
    ``workers`` processes, each running one job at a time with one thread for numba and OpenMP
    (``OMP_NUM_THREADS=1``, ``NUMBA_NUM_THREADS=1``, set by the pool's initializer).
``"ray"``
    ``ray.init(address=ray_address)``: ``None`` connects to the cluster named by ``RAY_ADDRESS``
    or a running local one (else starts one), ``"auto"`` to the running cluster on this node,
    ``"ray://host:10001"`` through Ray Client, ``"host:6379"`` as a driver on a cluster node,
    ``"local"`` starts a private local instance (``workers`` CPUs when > 0). Each job is a task
    with ``num_cpus=1`` and the same one-thread environment (``runtime_env`` ``env_vars``); at
    most ``workers`` tasks are in flight (``workers <= 0``: all are submitted and the cluster's
    CPUs decide). A task whose worker or node dies is retried by Ray (its default, 3 times); an
    exception raised by ``fn`` is not. An interrupt (Ctrl-C) cancels the submitted tasks. Ray is
    shut down at the end only if this call initialised it. Ray is an optional dependency
    (``pip install 'ray[client]==2.60.0'``, scanbot_bringup's extra ``ray``; ``[client]`` is
    needed for ``ray://`` addresses).

The ``fn`` contract (the same for both backends):

* ``fn`` is a module-level function (picklable by reference; on Ray every worker must be able
  to import it: the same workspace and venv on every node), takes the job dict and returns a
  dict. The returned dict is the job's summary, except for the optional key ``"files"``.
* ``"files"``: ``{relative path: bytes | str}``. The backend writes them **on the driver**
  under ``Path(job["out"])`` (parent folders created; each file written to ``<name>.tmp`` and
  renamed, so a file exists only complete; ``str`` as UTF-8), in the dict's order: put a
  resume marker (the episode JSON) last. Paths must be relative and stay inside ``out``. The
  summary returned by ``run_jobs`` has ``"files"`` removed. With this, workers need no shared
  filesystem: the results travel back with the task (fine for episode JSONs and PNGs of tens
  to hundreds of kB; use a shared filesystem for very large artefacts).
* A ``fn`` may still write into ``job["out"]`` itself and return no ``"files"``; with Ray that
  works only when ``out`` is on a filesystem every node mounts at the same path (or on one
  node).
* ``fn`` signals failure by raising; the job is reported as ``FAILED <id>: <repr(exception)>``
  (Ray's ``RayTaskError`` is unwrapped to the original exception, so both backends report the
  same text). An invalid ``"files"`` entry fails its job the same way.
* Summaries should be small. The progress bar shows ``summary["id"]`` (else ``job["id"]``)
  and ``SC=summary["sc"]`` when present. Job ids are ``job["id"]``, else the job's index.
* Jobs must be deterministic for their content (evaluate's episodes are, for their seed):
  neither the backend, nor the worker count, nor the completion order change the results.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

BACKENDS = ("process", "ray")
#: Every worker gets one thread for numba and OpenMP (Open3D): workers share the cores.
ONE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
#: The Ray version this workspace pins (requirements.txt, extra "ray").
RAY_PIN = "ray[client]==2.60.0"


def run_jobs(
    jobs: list[dict],
    fn: Callable[[dict], dict],
    workers: int,
    backend: str = "process",
    ray_address: str | None = None,
    progress: bool = True,
    pool: WorkerPool | None = None,
) -> list[dict]:
    """Run fn(job) for every job; returns the summaries of the successful ones (in job order);
    raises SystemExit(...) listing the failures after all ran. See the module docstring. With
    ``pool`` (:func:`worker_pool`) its workers and backend are used (``workers`` and
    ``backend`` are then ignored)."""
    if pool is None:  # workers for this call only
        with worker_pool(workers, backend, ray_address) as own:
            return run_jobs(jobs, fn, workers, progress=progress, pool=own)
    from tqdm import tqdm

    t0 = time.time()
    bar = tqdm(total=len(jobs), desc="episodes", unit="ep", file=sys.stderr, disable=not progress)
    results: dict[int, dict] = {}
    failures: list[tuple[str, str]] = []

    def done(i: int, get: Callable[[], dict]) -> None:
        """Job i finished: get() returns fn's result or raises fn's exception."""
        try:
            r = _finish(jobs[i], get())
            results[i] = r
            bar.set_postfix_str(_label(r, jobs[i], i))
        except Exception as exc:  # noqa: BLE001 - report every failed job, keep going
            failures.append((_job_id(jobs[i], i), repr(exc)))
        bar.update()

    try:
        if pool.backend == "ray":
            _run_ray(jobs, fn, pool.workers, done)
        elif pool.executor is None:
            for i, job in enumerate(jobs):
                done(i, lambda job=job: fn(job))
        else:
            futs = {pool.executor.submit(fn, job): i for i, job in enumerate(jobs)}
            for f in as_completed(futs):
                done(futs[f], f.result)
    finally:
        bar.close()
    if progress:
        print(f"{len(results)}/{len(jobs)} episodes in {time.time() - t0:.0f} s", file=sys.stderr)
    for jid, err in failures:
        print(f"FAILED {jid}: {err}", file=sys.stderr)
    if failures:
        raise SystemExit(f"{len(failures)} episodes failed (rerun the same command to retry)")
    return [results[i] for i in sorted(results)]


@dataclass
class WorkerPool:
    """Workers kept across :func:`run_jobs` calls (see :func:`worker_pool`)."""

    backend: str
    workers: int
    executor: ProcessPoolExecutor | None = None


@contextlib.contextmanager
def worker_pool(workers: int, backend: str = "process", ray_address: str | None = None):
    """A :class:`WorkerPool` for several :func:`run_jobs` calls: ``workers`` processes
    (forkserver, one thread each; none for ``workers <= 1``) or one Ray connection (made here
    unless one exists, shut down at the end if made here)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend: one of {BACKENDS}, got {backend!r}")
    if backend == "ray":
        ray = _import_ray()
        started = not ray.is_initialized()
        if started:
            ray.init(address=ray_address, **_ray_init_kwargs(ray_address, workers))
        try:
            yield WorkerPool("ray", workers)
        finally:
            if started:
                ray.shutdown()
    elif workers <= 1:
        yield WorkerPool("process", workers)
    else:
        # forkserver, not fork: a child forked from a process with threads (gRPC after Ray was
        # used, Open3D/numba thread pools) can crash (seen: SIGSEGV in cygrpc)
        ctx = multiprocessing.get_context("forkserver")
        with ProcessPoolExecutor(max_workers=workers, initializer=_one_thread,
                                 mp_context=ctx) as ex:  # fmt: skip
            yield WorkerPool("process", workers, ex)


def _one_thread() -> None:
    """Process-pool initializer: one thread each for numba and OpenMP (Open3D)."""
    os.environ.update(ONE_THREAD_ENV)


def _job_id(job: dict, i: int) -> str:
    return str(job.get("id", i)) if isinstance(job, dict) else str(i)


def _label(r: dict, job: dict, i: int) -> str:
    label = str(r.get("id", _job_id(job, i)))
    if isinstance(r.get("sc"), int | float):
        label += f" SC={r['sc']:.2f}"
    return label


def _finish(job: dict, result: dict) -> dict:
    """Write the result's "files" under job["out"] (on the driver); return the summary."""
    if not isinstance(result, dict):
        raise TypeError(f"fn must return a dict, got {type(result).__name__}")
    if "files" not in result:
        return result
    summary = dict(result)
    files = summary.pop("files") or {}
    if not isinstance(files, dict):
        raise TypeError(f'"files" must be a dict of path → bytes | str, got {type(files)}')
    if files and "out" not in job:
        raise ValueError('fn returned "files" but the job has no "out" directory')
    out = Path(job.get("out", "."))
    targets = []
    for rel, content in files.items():  # check every entry before writing any
        p = PurePosixPath(str(rel).replace(os.sep, "/"))
        if p.is_absolute() or not p.parts or ".." in p.parts:
            raise ValueError(f"files: {rel!r} is not a relative path inside the run directory")
        if not isinstance(content, bytes | bytearray | str):
            raise TypeError(f"files: {rel!r} must be bytes or str, got {type(content).__name__}")
        targets.append((out.joinpath(*p.parts), content))
    for path, content in targets:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        if isinstance(content, str):
            tmp.write_text(content, encoding="utf-8")
        else:
            tmp.write_bytes(bytes(content))
        os.replace(tmp, path)
    return summary


def _call(fn: Callable[[dict], dict], job: dict) -> dict:
    """The Ray task: fn(job) in a worker."""
    return fn(job)


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise SystemExit(
            f"--backend ray needs Ray: pip install '{RAY_PIN}' (scanbot_bringup's extra 'ray')"
        ) from exc
    return ray


def _ray_init_kwargs(ray_address: str | None, workers: int) -> dict:
    if ray_address == "local":  # a private instance: no dashboard, `workers` CPUs
        return {"include_dashboard": False, "num_cpus": workers if workers > 0 else None}
    return {}


def _run_ray(jobs, fn, workers: int, done) -> None:
    """The jobs as Ray tasks on the connection :func:`worker_pool` made (or found)."""
    ray = _import_ray()
    task = ray.remote(_call).options(num_cpus=1, runtime_env={"env_vars": dict(ONE_THREAD_ENV)})
    limit = workers if workers > 0 else len(jobs)
    todo = iter(range(len(jobs)))
    pending: dict = {}  # ObjectRef → job index

    def submit() -> None:
        i = next(todo, None)
        if i is not None:
            pending[task.remote(fn, jobs[i])] = i

    for _ in range(min(limit, len(jobs))):
        submit()
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                done(pending.pop(ref), lambda ref=ref: _ray_get(ray, ref))
                submit()
    except BaseException:  # Ctrl-C or a driver error: do not leave tasks running
        for ref in pending:
            with contextlib.suppress(Exception):  # best effort on the way out
                ray.cancel(ref, force=True)
        raise


def _ray_get(ray, ref):
    """ray.get, raising the task's own exception (not RayTaskError) when fn raised."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        cause = getattr(exc, "cause", None)
        if isinstance(cause, Exception):
            raise cause from None
        raise
