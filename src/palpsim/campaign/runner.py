"""Run a campaign's trials on a local process pool or a Dask cluster.

- Each trial runs in a worker: parameters validated again, generator built from the
  trial's own seed, result (or failure record with reason and traceback) written to its
  HDF5 file atomically by the worker. A trial that raises or diverges is recorded as
  failed and the campaign goes on; a worker process that dies is replaced and its trial
  retried once, then recorded as failed.
- Ctrl-C once: no new trials start, running ones finish and are kept. Twice: running
  trials are abandoned (their files never appear); everything already written stays.
- ``resume``: trials with a complete file are skipped (failed ones too, unless
  ``retry_failed``); stale temporary files are removed.
- ``OUT/.lock`` (``flock``) keeps two runs from writing one directory.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, SimulationDiverged, make_output_dir
from ..machine import cpu_counters, steal_pct
from . import store
from .spec import Campaign, RecordSpec, describe_value
from .trials import TrialContext, TrialResult, get_trial_kind, load_kind_modules
from .. import jsonio

__all__ = ["TrialTask", "RunReport", "run_campaign", "execute_trial", "default_workers"]

# Each worker is one process running one thread, so N workers use N cores; BLAS/OpenMP
# pools would otherwise oversubscribe them (assumed defaults; the user's settings win).
_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
# At most this many trials queued per worker, so Ctrl-C has little to cancel.
_QUEUE_PER_WORKER = 2
# The index is rewritten at most this often while running [s] (and always at the end).
_INDEX_INTERVAL_S = 1.0
# A trial whose worker died is tried this many times in all.
_MAX_ATTEMPTS = 2


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


@dataclass(frozen=True)
class TrialTask:
    """Everything a worker needs for one trial (picklable, JSON-able values)."""

    index: int
    trial_id: str
    seed: int
    repetition: int
    kind: str
    imports: tuple[str, ...]
    params: dict
    point: dict
    identity: dict
    campaign: str
    base_dir: str
    out_file: str
    record: dict
    rerun: str = "off"


@dataclass
class RunReport:
    """What a run did. ``trials_wall_s``: from the first trial submitted (workers started) to the last done;
    ``trials_cpu_s``: the CPU seconds its trials took in their workers (summed); ``host_steal_pct``: the
    share of the machine's CPU time the host took over the run (a virtual machine's steal, None where
    ``/proc/stat`` is missing)."""

    out_dir: str
    n_trials: int
    n_ok: int = 0
    n_failed: int = 0
    n_skipped: int = 0
    n_not_run: int = 0
    interrupted: bool = False
    wall_s: float = 0.0
    trials_wall_s: float = 0.0
    n_run: int = 0
    failures: list[dict] = field(default_factory=list)
    trials_cpu_s: float = 0.0
    host_steal_pct: float | None = None


def _worker_init() -> None:
    # The terminal sends Ctrl-C to the whole process group; only the parent decides.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _warm(imports: tuple[str, ...], rerun: bool) -> int:
    load_kind_modules(imports)
    import h5py  # noqa: F401

    if rerun:
        import rerun  # noqa: F401
    time.sleep(0.05)  # hold this worker so the next warm-up task starts another
    return os.getpid()


def _check_result(result: TrialResult, ctx: TrialContext) -> None:
    for name, entry in result.arrays.items():
        if entry.data.dtype.kind in "fc" and not entry.allow_nan:
            ctx.check_finite(name, entry.data)


def execute_trial(task: TrialTask) -> dict[str, Any]:
    """Run one trial and write its file (runs in a worker; exceptions become a failure record)."""
    from ..viz.rerun import NullRecorder, parse_rerun_arg

    t0, c0 = time.perf_counter(), time.process_time()
    started = store.utc_now()
    record = RecordSpec.model_validate(task.record)
    status, reason, failure_type, tb, result = "ok", "", "", "", None
    rec = NullRecorder()
    try:
        rec = parse_rerun_arg(task.rerun).open(task.trial_id, task.index)
        load_kind_modules(task.imports)
        kind = get_trial_kind(task.kind)
        params = kind.params_model.model_validate(task.params, context={"base_dir": task.base_dir})
        rng = np.random.default_rng(task.seed)
        ctx = TrialContext(task.trial_id, task.index, task.seed, task.repetition, record, rec, Path(task.base_dir))
        result = kind.run_fn(params, rng, ctx)
        if not isinstance(result, TrialResult):
            raise TypeError(f"trial kind {task.kind!r} returned {type(result).__name__}, expected TrialResult")
        _check_result(result, ctx)
    except SimulationDiverged as exc:
        status, reason, failure_type, tb = "failed", f"diverged: {exc}", "SimulationDiverged", traceback.format_exc()
        result = None
    except Exception as exc:
        status, reason, failure_type, tb = "failed", f"{type(exc).__name__}: {exc}", type(exc).__name__, traceback.format_exc()
        result = None
    finally:
        try:
            rec.close()
        except Exception:  # a viewer that went away must not lose the trial's data
            pass
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    from .. import __version__

    meta = {
        "trial_id": task.trial_id, "index": task.index, "campaign": task.campaign, "kind": task.kind,
        "seed": task.seed, "repetition": task.repetition, "status": status, "reason": reason,
        "failure_type": failure_type, "traceback": tb, "params": task.params, "point": task.point,
        "identity": task.identity, "wall_s": wall, "cpu_s": cpu, "started_utc": started,
        "finished_utc": store.utc_now(), "palpsim_version": __version__, "pid": os.getpid(),
    }
    store.write_trial(task.out_file, meta, result, record)
    return {"trial_id": task.trial_id, "status": status, "reason": reason, "wall_s": wall, "cpu_s": cpu}


class _Interrupt:
    """First SIGINT: stop submitting. Second: raise KeyboardInterrupt (abandon running trials)."""

    def __init__(self) -> None:
        self.stop = False
        self._old = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.stop:
            raise KeyboardInterrupt
        self.stop = True
        print("\ninterrupt: no new trials; waiting for running ones (Ctrl-C again to abandon them)",
              file=sys.stderr, flush=True)

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return False


class _Lock:
    def __init__(self, out_dir: Path):
        self.path = out_dir / ".lock"
        self.fd = None

    def __enter__(self):
        import fcntl

        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self.fd)
            self.fd = None
            raise ConfigError("--out", str(self.path.parent), "a directory no other running campaign is writing") from None
        os.ftruncate(self.fd, 0)
        os.write(self.fd, f"{os.getpid()}\n".encode())
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            os.close(self.fd)  # releases the flock
        return False


def _row(t, status: str, meta: dict | None, axes: list[str]) -> dict[str, Any]:
    row = {"index": t.index, "trial_id": t.trial_id, "status": status, "repetition": t.repetition,
           "seed": t.seed, "file": f"{store.TRIALS_DIR}/{t.trial_id}.h5",
           "params_json": jsonio.dumps(t.params, sort_keys=True)}
    for a in axes:
        row[a] = describe_value(t.point[a])
    if meta:
        row["reason"] = meta.get("reason", "")
        row["wall_s"] = f"{float(meta.get('wall_s', 0.0)):.4f}"
    return row


def run_campaign(
    campaign: Campaign,
    out_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    retry_failed: bool = False,
    rerun: str = "off",
    progress: bool = True,
) -> RunReport:
    """Run (or resume) ``campaign`` into ``out_dir``.

    Args:
        workers: local processes (default: the CPUs this process may use; 0 runs trials
            in this process, for debugging). With ``scheduler="local"``: Dask workers.
        scheduler: a Dask scheduler address (``tcp://host:8786``), or ``"local"`` for a
            ``distributed.LocalCluster`` of ``workers`` single-threaded processes.
        resume: skip trials whose file is complete; refuses a directory holding a
            campaign with a different config.
        retry_failed: with ``resume``, run failed trials again too.
        rerun: ``off|save:PATH|spawn|connect:ADDRESS`` (one recording per trial).
    """
    from ..viz.rerun import parse_rerun_arg

    t_start = time.perf_counter()
    sink = parse_rerun_arg(rerun).for_campaign(len(campaign.trials))
    if workers is not None and workers < 0:
        raise ConfigError("--workers", workers, ">= 0")
    out = make_output_dir("--out", out_dir)
    (out / store.TRIALS_DIR).mkdir(exist_ok=True)
    with _Lock(out):
        manifest = _open_manifest(campaign, out, resume)
        for stale in (out / store.TRIALS_DIR).glob(".*.tmp-*"):
            stale.unlink(missing_ok=True)  # a killed run's partial file; its trial reruns
        axes = list(campaign.axes)
        rows: dict[str, dict] = {}
        todo = []
        report = RunReport(str(out), len(campaign.trials))
        for t in campaign.trials:
            meta = store.trial_meta(store.trial_path(out, t.trial_id), t.trial_id)
            st = None if meta is None else str(meta.get("status"))
            if st == "ok" or (st == "failed" and not retry_failed):
                rows[t.trial_id] = _row(t, st, meta, axes)
                report.n_skipped += 1
            else:
                rows[t.trial_id] = _row(t, "pending", None, axes)
                todo.append(t)
        if workers is None:
            workers = max(1, min(default_workers(), len(todo) or 1))
        sink = sink.prepare()
        rr_str = str(sink) if sink.enabled else "off"
        tasks = [
            TrialTask(t.index, t.trial_id, t.seed, t.repetition, campaign.spec.trial, tuple(campaign.spec.imports),
                      t.params, t.point, t.identity, campaign.spec.name, str(campaign.base_dir),
                      str(store.trial_path(out, t.trial_id)), campaign.spec.record.model_dump(mode="json"), rr_str)
            for t in todo
        ]
        run_entry = {"started_utc": store.utc_now(), "workers": workers, "scheduler": scheduler, "resume": resume,
                     "retry_failed": retry_failed, "rerun": str(sink), "n_to_run": len(tasks), "finished_utc": None,
                     "status": "running"}
        manifest.setdefault("runs", []).append(run_entry)
        store.write_manifest(out, manifest)
        store.write_index(out, [rows[t.trial_id] for t in campaign.trials], axes)

        state = {"last_index": time.monotonic()}
        ticks = cpu_counters()

        def on_done(task: TrialTask, outcome: dict) -> None:
            row = rows[task.trial_id]
            row.update(status=outcome["status"], reason=outcome.get("reason", ""),
                       wall_s=f"{float(outcome.get('wall_s', 0.0)):.4f}")
            report.n_run += 1
            report.trials_cpu_s += float(outcome.get("cpu_s", 0.0))
            if outcome["status"] == "ok":
                report.n_ok += 1
            else:
                report.n_failed += 1
                report.failures.append({"trial_id": task.trial_id, "index": task.index, "reason": outcome.get("reason", "")})
            if bar is not None:
                bar.set_postfix_str(f"failed={report.n_failed}", refresh=False)
                bar.update(1)
            if time.monotonic() - state["last_index"] >= _INDEX_INTERVAL_S:
                store.write_index(out, [rows[t.trial_id] for t in campaign.trials], axes)
                state["last_index"] = time.monotonic()

        bar = None
        if progress and tasks:
            from tqdm import tqdm

            bar = tqdm(total=len(tasks), desc=campaign.spec.name, unit="trial", file=sys.stderr, dynamic_ncols=True,
                       mininterval=0.5, postfix="failed=0")
        try:
            with _Interrupt() as intr:
                try:
                    if not tasks:
                        t_first = time.perf_counter()
                    elif scheduler:
                        t_first = _run_dask(tasks, scheduler, workers, on_done, intr, sink.enabled)
                    elif workers == 0:
                        t_first = _run_inline(tasks, on_done, intr)
                    else:
                        t_first = _run_pool(tasks, workers, on_done, intr, sink.enabled, _affinity_keys(campaign, todo))
                    if tasks:
                        report.trials_wall_s = time.perf_counter() - t_first
                except KeyboardInterrupt:
                    intr.stop = True
                report.interrupted = intr.stop
        finally:
            if bar is not None:
                bar.close()
            report.n_not_run = sum(1 for r in rows.values() if r["status"] == "pending")
            report.wall_s = time.perf_counter() - t_start
            report.host_steal_pct = steal_pct(ticks, cpu_counters())
            store.write_index(out, [rows[t.trial_id] for t in campaign.trials], axes)
            counts = {s: sum(1 for r in rows.values() if r["status"] == s) for s in ("ok", "failed", "pending")}
            run_entry.update(finished_utc=store.utc_now(), wall_s=round(report.wall_s, 3),
                             trials_cpu_s=round(report.trials_cpu_s, 3),
                             host_steal_pct=None if report.host_steal_pct is None else round(report.host_steal_pct, 2),
                             status="interrupted" if report.interrupted else "finished",
                             n_ok=report.n_ok, n_failed=report.n_failed, n_not_run=report.n_not_run)
            manifest["status"] = counts
            store.write_manifest(out, manifest)
    return report


def _open_manifest(campaign: Campaign, out: Path, resume: bool) -> dict:
    mpath = out / store.MANIFEST
    if mpath.exists():
        old = store.read_manifest(out)
        if not resume:
            raise ConfigError("--out", str(out), f"a new or empty directory (it holds campaign {old.get('name')!r}; "
                              "pass --resume to continue it)")
        if old.get("config_sha256") != campaign.config_hash:
            raise ConfigError("--resume", str(out), f"a directory of the same config (it holds config "
                              f"{str(old.get('config_sha256'))[:12]}, this file is {campaign.config_hash[:12]}; "
                              "use a new --out)")
        return old
    if not resume and any((out / store.TRIALS_DIR).iterdir()):
        raise ConfigError("--out", str(out), "a new or empty directory (it has trial files but no manifest)")
    env = store.environment_info()
    return {
        "format": "palpsim-campaign", "format_version": store.FORMAT_VERSION, "name": campaign.spec.name,
        "kind": campaign.spec.trial, "description": campaign.spec.description, "created_utc": store.utc_now(),
        **env,
        "config_file": str(campaign.path) if campaign.path else None, "config_sha256": campaign.config_hash,
        "config": campaign.config, "config_text": campaign.text, "n_trials": len(campaign.trials),
        "axes": {k: v for k, v in campaign.axes.items()}, "repetitions": campaign.spec.repetitions,
        "trials_dir": store.TRIALS_DIR, "index": store.INDEX,
    }


def _record_lost(task: TrialTask, reason: str, exc: BaseException | None) -> dict:
    """Write a failure record for a trial whose worker could not report (died, unpicklable, ...)."""
    tb = "".join(traceback.format_exception(exc)) if exc is not None else ""
    meta = {"trial_id": task.trial_id, "index": task.index, "campaign": task.campaign, "kind": task.kind,
            "seed": task.seed, "repetition": task.repetition, "status": "failed", "reason": reason,
            "failure_type": type(exc).__name__ if exc else "", "traceback": tb, "params": task.params,
            "point": task.point, "identity": task.identity, "wall_s": 0.0, "finished_utc": store.utc_now()}
    try:
        store.write_trial(task.out_file, meta, None, RecordSpec.model_validate(task.record))
    except OSError:
        pass
    return {"status": "failed", "reason": reason, "wall_s": 0.0}


def _run_inline(tasks, on_done, intr) -> float:
    t_first = time.perf_counter()
    for task in tasks:
        if intr.stop:
            break
        on_done(task, execute_trial(task))
    return t_first


def _mp_context():
    methods = mp.get_all_start_methods()
    return mp.get_context("forkserver" if "forkserver" in methods else "spawn")


def _set_thread_env() -> None:
    for k in _THREAD_ENV:
        os.environ.setdefault(k, "1")


def _kill_workers(ex: cf.ProcessPoolExecutor) -> None:
    # concurrent.futures has no public "terminate" before Python 3.14.
    for p in list(getattr(ex, "_processes", {}).values()):
        try:
            p.terminate()
        except Exception:
            pass


def _affinity_keys(campaign, todo) -> dict[str, str] | None:
    """{trial_id: key} of the kind's ``affinity`` (None when it has none)."""
    fn = getattr(campaign.kind, "affinity", None)
    if fn is None:
        return None
    return {t.trial_id: str(fn(campaign.validated_params(t))) for t in todo}


def _next_task(queue: list[TrialTask], keys: dict[str, str] | None, busy: set, prefer: list) -> TrialTask:
    """Pop the next task (``queue`` holds the front at its end). With affinity ``keys``: the
    first queued task with a key in ``prefer`` (the keys of the trials that just finished,
    whose workers are the idle ones), else the first whose key no running trial has, else
    the front."""
    if keys is None:
        return queue.pop()
    while prefer:
        want = prefer.pop(0)
        for i in range(len(queue) - 1, -1, -1):
            if keys[queue[i].trial_id] == want:
                return queue.pop(i)
    for i in range(len(queue) - 1, -1, -1):
        if keys[queue[i].trial_id] not in busy:
            return queue.pop(i)
    return queue.pop()


def _run_pool(tasks: list[TrialTask], workers: int, on_done, intr, rerun: bool,
              affinity: dict[str, str] | None = None) -> float:
    _set_thread_env()
    imports = tasks[0].imports
    queue = list(reversed(tasks))
    # With affinity, no more trials in flight than workers: the trial submitted when one finishes goes
    # to the worker that ran it (the only idle one, unless two finish together), so it can reuse its state.
    in_flight = workers if affinity else _QUEUE_PER_WORKER * workers
    prefer: list[str] = []
    attempts: dict[str, int] = {}
    t_first = time.perf_counter()
    while queue and not intr.stop:
        ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=_mp_context(), initializer=_worker_init)
        broken = False
        running: dict[cf.Future, TrialTask] = {}
        try:
            cf.wait([ex.submit(_warm, imports, rerun) for _ in range(workers)])
            if not attempts:
                t_first = time.perf_counter()
            while (queue or running) and not broken:
                while queue and not intr.stop and len(running) < in_flight:
                    busy = {affinity[t.trial_id] for t in running.values()} if affinity else set()
                    task = _next_task(queue, affinity, busy, prefer)
                    attempts[task.trial_id] = attempts.get(task.trial_id, 0) + 1
                    running[ex.submit(execute_trial, task)] = task
                if not running:
                    break
                done, _ = cf.wait(running, timeout=0.5, return_when=cf.FIRST_COMPLETED)
                if intr.stop:
                    for fut in [f for f in running if not f.running() and not f.done()]:
                        if fut.cancel():
                            queue.append(running.pop(fut))
                for fut in done:
                    task = running.pop(fut)
                    if affinity:
                        prefer.append(affinity[task.trial_id])
                    try:
                        on_done(task, fut.result())
                    except cf.process.BrokenProcessPool:
                        broken = True
                        running[fut] = task
                    except Exception as exc:  # e.g. the result file could not be written
                        on_done(task, _record_lost(task, f"{type(exc).__name__}: {exc}", exc))
            if broken:
                # A worker died (segfault, OOM kill): retry its trials once in a fresh pool.
                for fut, task in running.items():
                    if attempts[task.trial_id] >= _MAX_ATTEMPTS:
                        on_done(task, _record_lost(task, "worker process died while running this trial", None))
                    else:
                        queue.append(task)
        except KeyboardInterrupt:
            _kill_workers(ex)
            ex.shutdown(wait=True, cancel_futures=True)
            raise
        finally:
            ex.shutdown(wait=True, cancel_futures=True)
    return t_first


def _run_dask(tasks: list[TrialTask], scheduler: str, workers: int, on_done, intr, rerun: bool) -> float:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler == "local":
        _set_thread_env()
        cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                               dashboard_address=None)
        address = cluster.scheduler_address
    else:
        address = scheduler
    try:
        try:
            client = Client(address, timeout="30s")
        except OSError as exc:
            raise ConfigError("--scheduler", scheduler, f"the address of a reachable Dask scheduler ({exc})") from None
        with client:
            client.run(_warm, tasks[0].imports, rerun)
            t_first = time.perf_counter()
            by_key = {}
            futs = []
            for task in tasks:
                fut = client.submit(execute_trial, task, key=f"palpsim-{task.trial_id}-{os.getpid()}-{time.time_ns()}",
                                    pure=False, retries=0)
                by_key[fut.key] = task
                futs.append(fut)
            ac = as_completed(futs)
            for fut in ac:
                task = by_key[fut.key]
                if fut.status == "cancelled":
                    continue
                try:
                    outcome = fut.result()
                except Exception as exc:  # worker died (KilledWorker) or the file could not be written
                    outcome = _record_lost(task, f"{type(exc).__name__}: {exc}", exc)
                on_done(task, outcome)
                if intr.stop:
                    pending = [f for f in futs if not f.done()]
                    client.cancel(pending)
                    break
    finally:
        if cluster is not None:
            cluster.close()
    return t_first


def report_dict(r: RunReport) -> dict:
    return asdict(r)
