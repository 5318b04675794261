"""A corpus of clips: one fit per clip, spread over processes and machines with Dask; resumable.

:func:`fit_many` submits one :func:`fit_task` per clip to a ``dask.distributed`` cluster: by default a
``LocalCluster`` of one single-threaded worker process per core, or the cluster of a given
``client`` / scheduler address. Each worker runs one fit at a time (one thread), and JAX/XLA in it is
limited to one thread by :data:`WORKER_ENV` (set by the nanny before the worker starts, so before jax
is imported; on a cluster started by hand, start the workers with ``--nthreads 1`` and these
variables set, see the README).

Faults:

* a clip whose ``DIR/<clip>/params.json`` is complete is not fitted again (:func:`~fitting.orchestrate.is_complete`);
* a clip that fails (unreadable video, no opening, a diverging fit) becomes a row with its one-line
  error and does not stop the others; the error is kept in ``DIR/<clip>/failed.json``, so a rerun
  does not try it again unless asked (``retry_failed``);
* a worker killed in the middle of a fit has its clip rerun elsewhere by the scheduler (up to
  ``distributed.scheduler.allowed-failures`` times); every output is written whole or not at all, so
  nothing is half-written;
* Ctrl-C cancels what is running and leaves ``results.csv`` with the complete results only.

Outputs: ``DIR/<clip>/`` as ``jaxlips fit`` writes it, ``DIR/results.csv`` (one row per clip:
:data:`RESULT_COLUMNS`, rewritten after each clip) and ``DIR/summary.png``.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from jaxlips.xla_flags import ONE_THREAD
from jaxlips.xla_flags import merged as merged_xla_flags

__all__ = ["fit_many", "fit_task", "worker_environment", "clip_names", "read_clip_list", "population", "RESULT_COLUMNS", "WORKER_ENV"]

#: Environment of each worker process: XLA, OpenMP and BLAS limited to one thread, so that one worker
#: per core runs one fit per core (measured on this 2-core machine: see the closing note of the corpus issue).
WORKER_ENV = {
    # the YNNPACK workaround and one XLA thread (jaxlips.xla_flags; only --flags: XLA stops reading at a
    # word that is not one). fit_task puts both in again: the Dask nanny sets this environment after the
    # worker has imported the parent's main module, and so after jaxlips had put its workaround in.
    "XLA_FLAGS": merged_xla_flags(None, ONE_THREAD),
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENCV_LOG_LEVEL": "SILENT",  # a clip that OpenCV cannot read is that clip's one-line error, not log noise
    "OPENCV_FFMPEG_LOGLEVEL": "-8",
}
#: The saliva parameters every row reports (others fitted are added after them).
REPORTED = ("glue_strength", "evaporation_rate", "onset", "muscle_gain")
#: Columns of ``results.csv``, before the parameters' (value and standard error per parameter).
RESULT_COLUMNS = (
    "clip", "source", "status", "converged", "error", "l2_ratio_area", "l2_ratio_width", "l2_ratio_height",
    "iterations", "simulations", "wall_time_s", "worker", "undetermined",
)


def read_clip_list(path: str | os.PathLike) -> list[str]:
    """The clips listed in a text file, one path per line (blank lines and ``#`` comments skipped);
    relative paths are taken from the list's folder."""
    from .errors import FitError

    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as exc:
        raise FitError(f"cannot read the clip list {p}: {exc.strerror or exc}") from None
    base = p.parent
    out = []
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if line:
            q = Path(line)
            out.append(str(q if q.is_absolute() else base / q))
    return out


def clip_names(clips: Sequence[str]) -> list[str]:
    """A distinct output folder name per clip: its file stem, with its parent folders' names put in
    front where two clips share a stem."""
    paths = [Path(c) for c in clips]
    names = [p.stem for p in paths]
    depth = 1
    while len(set(names)) < len(names) and depth < 8:
        seen = {}
        for n in names:
            seen[n] = seen.get(n, 0) + 1
        names = [("_".join(p.parts[-1 - depth:-1] + (p.stem,)) if seen[n] > 1 else n) for p, n in zip(paths, names)]
        depth += 1
    if len(set(names)) < len(names):
        names = [f"{i:04d}_{n}" for i, n in enumerate(names)]
    return names


def _worker_id() -> str:
    import socket

    return f"{socket.gethostname()}:{os.getpid()}"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 300 else text[:297] + "..."


def _row_of(doc: dict, clip: str, name: str, status: str) -> dict:
    ratio = doc.get("l2_ratio_nonsticky_over_sticky") or {}
    row = {
        "clip": name, "source": clip, "status": status, "converged": bool(doc.get("converged")), "error": "",
        "l2_ratio_area": ratio.get("area"), "l2_ratio_width": ratio.get("width"), "l2_ratio_height": ratio.get("height"),
        "iterations": doc.get("iterations"), "simulations": doc.get("simulations"),
        "wall_time_s": doc.get("total_wall_time_s", doc.get("wall_time_s")), "worker": doc.get("worker", ""),
        # the parameters the clip did not determine (fitting.identifiability), space-separated
        "undetermined": " ".join((doc.get("identifiability") or {}).get("undetermined", [])),
    }
    for n in doc.get("parameters", []):
        row[n] = doc.get(n)
        row[f"{n}_stderr"] = doc.get(f"{n}_stderr")
    return row


FAILED = "failed.json"


def worker_environment() -> dict[str, str]:
    """Put :data:`WORKER_ENV` into this process's environment where it is not set (a worker started
    by hand), with the YNNPACK workaround and one XLA thread merged into whatever ``XLA_FLAGS`` it has;
    returns the resulting ``XLA_FLAGS`` and thread limits. Effective only before JAX starts its backend
    (a fresh worker's first clip).

    Why the merge: a ``LocalCluster``'s nanny sets the worker's environment after the worker process
    has imported the parent's main module (``jaxlips fit-many`` imports jaxlips, which had put the
    workaround into ``XLA_FLAGS``), so ``env=`` replaces the flags jaxlips set. Measured, a coarse 0.6 s
    clip of one LM step: 25.6 s in such a worker, 20.6 s in a process without the workaround, 12.2 s
    with it."""
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)
    os.environ["XLA_FLAGS"] = merged_xla_flags(os.environ.get("XLA_FLAGS"), ONE_THREAD)
    return {k: os.environ[k] for k in ("XLA_FLAGS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}


def fit_task(clip: str, out: str, options: dict) -> dict:
    """Fit one clip into ``out`` (a worker's task); returns its row of ``results.csv``. A clip that
    fails gives a row with ``status = "failed"`` and the one-line error (also written to
    ``out/failed.json``) instead of raising. A clip whose result is complete already (a task run
    again after its worker died, once its row was lost) is not fitted again.

    Each fit compiles its own simulations; the worker's compiled code is dropped after the clip
    (``jax.clear_caches``): without that a worker's memory grew by ~0.1 GB per clip (measured: two
    workers at 3.4 and 2.8 GB after ~35 clips each, then an LLVM "Cannot allocate memory")."""
    worker_environment()
    # compiled simulations shared by the corpus' worker processes (on one file system)
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(Path(out).parent / ".xla-cache"))
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
    import json

    import jax

    from jaxlips.io.json_file import write_json

    from .orchestrate import fit_clip, is_complete

    name = Path(out).name
    if is_complete(out):
        return _row_of(json.loads((Path(out) / "params.json").read_text()), clip, name, "done")
    worker = _worker_id()
    t0 = time.perf_counter()
    (Path(out) / FAILED).unlink(missing_ok=True)
    try:
        result = fit_clip(clip, out, progress=False, extra={"worker": worker}, **options)
    except Exception as exc:  # noqa: BLE001 - every failure of one clip is that clip's row, never the corpus'
        row = {"clip": name, "source": clip, "status": "failed", "converged": False, "error": _one_line(exc),
               "wall_time_s": time.perf_counter() - t0, "worker": worker}
        write_json(Path(out) / FAILED, row)
        return row
    finally:
        jax.clear_caches()
    return _row_of(result.to_dict(), clip, name, "fitted")


def _write_results(path: Path, rows: list[dict]) -> None:
    import csv

    from jaxlips.io.atomic import atomic_open

    params = [n for n in REPORTED if any(n in r for r in rows)]
    params += sorted({k for r in rows for k in r if k not in RESULT_COLUMNS and not k.endswith("_stderr")} - set(params))
    cols = list(RESULT_COLUMNS[:4]) + [c for n in params for c in (n, f"{n}_stderr")] + list(RESULT_COLUMNS[4:])
    with atomic_open(path, "w") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(c) is None else (f"{r[c]:.9g}" if isinstance(r.get(c), float) else r.get(c))
                        for c in cols])


def population(rows: Iterable[dict], name: str) -> dict:
    """Are the per-clip values of ``name`` consistent with one population value? The inverse-variance
    weighted mean, χ² of the values about it with their standard errors, its degrees of freedom and
    χ²/dof (≈ 1: one value within the error bars; ≫ 1: the clips differ by more than their errors)."""
    v = np.array([r[name] for r in rows if r.get("status") in ("fitted", "done") and r.get("converged")
                  and r.get(name) is not None and r.get(f"{name}_stderr")], float)
    se = np.array([r[f"{name}_stderr"] for r in rows if r.get("status") in ("fitted", "done") and r.get("converged")
                   and r.get(name) is not None and r.get(f"{name}_stderr")], float)
    ok = np.isfinite(v) & np.isfinite(se) & (se > 0)
    v, se = v[ok], se[ok]
    if len(v) < 2:
        return {"n": int(len(v))}
    w = 1.0 / se**2
    mean = float(np.sum(w * v) / np.sum(w))
    chi2 = float(np.sum(((v - mean) / se) ** 2))
    dof = len(v) - 1
    return {"n": int(len(v)), "weighted_mean": mean, "weighted_mean_se": float(1.0 / math.sqrt(np.sum(w))),
            "median": float(np.median(v)), "chi2": chi2, "dof": dof, "chi2_per_dof": chi2 / dof}


def _plot_summary(path: Path, rows: list[dict]) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from jaxlips.io.atomic import atomic_open

    good = [r for r in rows if r.get("status") in ("fitted", "done") and r.get("glue_strength") is not None
            and r.get("evaporation_rate") is not None]
    fig = Figure(figsize=(12, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax, hg, he = fig.subplots(1, 3)
    def log_bar(v, se):  # the fit is in log space: v·exp(±SE/v), capped at a factor e³ for the plot
        sig = min(3.0, (se or 0.0) / v) if se is not None and np.isfinite(se) else 3.0
        return [[v - v * math.exp(-sig)], [v * math.exp(sig) - v]]

    for r in good:
        g, e = r["glue_strength"], r["evaporation_rate"]
        ax.errorbar(g, e, xerr=log_bar(g, r.get("glue_strength_stderr")), yerr=log_bar(e, r.get("evaporation_rate_stderr")),
                    fmt="o" if r.get("converged") else "x", ms=4, color="C0" if r.get("converged") else "C3",
                    alpha=0.6, lw=0.6)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("glue strength")
    ax.set_ylabel("evaporation rate (1/s)")
    n_failed = sum(r.get("status") == "failed" for r in rows)
    ax.set_title(f"{len(good)} clips ({sum(bool(r.get('converged')) for r in good)} converged, x: not; "
                 f"{n_failed} failed); bars ±1 SE in log, ≤ e³", fontsize=8)
    ax.grid(alpha=0.3)
    for a, name, label in ((hg, "glue_strength", "glue strength"), (he, "evaporation_rate", "evaporation rate (1/s)")):
        vals = [r[name] for r in good if r.get("converged") and r.get(name) is not None]
        if vals:
            a.hist(vals, bins=max(5, min(30, len(vals) // 2)), color="C0", alpha=0.8)
        pop = population(rows, name)
        a.set_title((f"weighted mean {pop['weighted_mean']:.3g}, χ²/dof {pop['chi2_per_dof']:.2g} "
                     f"({pop['n']} clips)") if "chi2_per_dof" in pop else label, fontsize=8)
        a.set_xlabel(label)
        a.set_ylabel("clips")
        a.grid(alpha=0.3)
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)


def _eta(done: int, total: int, t0: float) -> str:
    if done == 0:
        return "?"
    left = (time.perf_counter() - t0) / done * (total - done)
    return f"{left / 60:.1f} min" if left >= 90 else f"{left:.0f} s"


def fit_many(
    clips: Sequence[str | os.PathLike],
    out: str | os.PathLike,
    *,
    client=None,
    scheduler: str | None = None,
    workers: int | None = None,
    retry_failed: bool = False,
    progress: bool = True,
    **options,
) -> list[dict]:
    """Fit every clip (one :func:`fitting.orchestrate.fit_clip` each, with ``options``) into ``out``/<clip>/.

    Args:
        clips: video files (or curves CSVs).
        out: the corpus folder: per-clip folders, ``results.csv``, ``summary.png``.
        client: a ``dask.distributed.Client`` to use (a notebook's own); else ``scheduler`` (an address
            such as ``tcp://host:8786``), else a ``LocalCluster`` of ``workers`` single-threaded worker
            processes (default: one per core), closed at the end.
        retry_failed: fit again the clips that failed in an earlier run (default: keep their error).
        progress: report clips done out of total with an estimate of the time left, on stderr.
        options: :func:`~fitting.orchestrate.fit_clip`'s keyword arguments (not ``out``/``progress``).

    Returns:
        The rows of ``results.csv`` in the order of ``clips`` (dicts; ``status`` "fitted", "done"
        (complete from an earlier run, not fitted again) or "failed" with ``error``).
    """
    from jaxlips.io.atomic import check_writable

    from .orchestrate import is_complete
    from .errors import FitError

    for bad in ("out", "progress", "extra"):
        if bad in options:
            raise FitError(f"fit_many: {bad!r} is not a per-clip option")
    clips = [str(c) for c in clips]
    if not clips:
        raise FitError("no clips to fit")
    out = Path(out)
    check_writable(out, folder=True)
    names = clip_names(clips)
    rows: dict[str, dict] = {}
    todo = []
    import json

    for clip, name in zip(clips, names):
        failed = out / name / FAILED
        if is_complete(out / name):
            rows[name] = _row_of(json.loads((out / name / "params.json").read_text()), clip, name, "done")
        elif failed.is_file() and not retry_failed:
            try:
                rows[name] = {**json.loads(failed.read_text()), "clip": name, "source": clip}
            except ValueError:
                todo.append((clip, name))
        else:
            todo.append((clip, name))

    def say(text: str) -> None:
        if progress:
            print(text, file=sys.stderr, flush=True)

    def ordered() -> list[dict]:
        return [rows[n] for n in names if n in rows]

    if len(rows):
        n_failed = sum(r["status"] == "failed" for r in rows.values())
        say(f"{len(rows)} of {len(clips)} clips done in an earlier run ({n_failed} failed): not fitted again"
            + (" (retry_failed / --retry-failed fits the failed ones again)" if n_failed else ""))
    if todo:
        own = None
        if client is None:
            from dask.distributed import Client, LocalCluster

            if scheduler:
                client = own = Client(scheduler)
            else:
                n = int(workers or os.cpu_count() or 1)
                cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, env=WORKER_ENV,
                                       dashboard_address=":0")
                client = own = Client(cluster)
        try:
            link = getattr(client, "dashboard_link", None)
            if link:
                say(f"Dask dashboard: {link}")
            n_workers = len(client.scheduler_info().get("workers", {}))
            say(f"fitting {len(todo)} clips on {n_workers} workers")
            _run(client, todo, out, options, rows, say, lambda: _write_results(out / "results.csv", ordered()))
        finally:
            if own is not None:
                cluster = getattr(own, "cluster", None)
                own.close()
                if cluster is not None:
                    cluster.close()
    done = ordered()
    _write_results(out / "results.csv", done)
    _plot_summary(out / "summary.png", done)
    n_ok = sum(r["status"] != "failed" for r in done)
    say(f"{n_ok} of {len(clips)} clips have a result ({sum(bool(r.get('converged')) for r in done)} converged); "
        f"wrote {out / 'results.csv'} and {out / 'summary.png'}")
    return done


def _run(client, todo, out: Path, options: dict, rows: dict, say, save) -> None:
    """Submit the clips, collect the rows as they complete (rewriting results.csv each time); on
    Ctrl-C cancel what is left and keep the complete rows."""
    from dask.distributed import as_completed

    import uuid

    run = uuid.uuid4().hex[:8]  # readable task keys in the dashboard, distinct across runs on one cluster
    futures = {client.submit(fit_task, clip, str(out / name), options, key=f"fit-{name}-{run}", pure=False):
               (clip, name) for clip, name in todo}
    t0 = time.perf_counter()
    try:
        for k, fut in enumerate(as_completed(futures), start=1):
            clip, name = futures[fut]
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker after repeated worker deaths
                row = {"clip": name, "source": clip, "status": "failed", "converged": False,
                       "error": f"{type(exc).__name__}: {_one_line(exc)}"}
            fut.release()  # the row is ours: the scheduler need not keep (or recompute) it
            rows[name] = row
            save()
            state = row["status"] if row["status"] != "failed" else f"failed: {row['error']}"
            say(f"[{k}/{len(todo)}] {name}: {state}; time left ~{_eta(k, len(todo), t0)}")
    except KeyboardInterrupt:
        client.cancel(list(futures))
        save()
        raise
