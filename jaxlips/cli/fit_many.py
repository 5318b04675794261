"""``jaxlips fit-many``: fit a corpus of clips, one ``jaxlips fit`` each, spread over processes with Dask.

By default a Dask ``LocalCluster`` runs one single-threaded worker process per core on this machine;
``--scheduler tcp://HOST:8786`` sends the same work to a running Dask cluster instead (see the README:
``dask scheduler`` on one machine, ``dask worker tcp://HOST:8786 --nthreads 1`` on each). Every clip
gets the options of ``jaxlips fit``.

Outputs: DIR/<clip>/ (params.json, curves.csv, fit.png, as 'jaxlips fit' writes them), DIR/results.csv
(one row per clip: values, standard errors, convergence, L2 ratio to the non-sticky fit, simulations,
wall time, worker, error) and DIR/summary.png (glue strength against evaporation rate with error
bars, and each parameter's distribution).

A rerun skips the clips that have a complete result, and the ones that failed (their error is kept in
DIR/<clip>/failed.json) unless --retry-failed. A clip that fails does not stop the others; a worker
killed mid-fit has its clip rerun on another worker; Ctrl-C (or SIGTERM, as a batch system sends it)
stops and leaves only complete results.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from jaxlips.cli.fit import add_fit_options, clip_options
from jaxlips.errors import JaxlipsError

__all__ = ["add_parser", "run_fit_many"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("fit-many", help="fit many clips (a corpus) in parallel with Dask; resumable",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("clips", nargs="*", metavar="CLIP", help="video files (or curves CSVs) to fit")
    p.add_argument("--list", dest="clip_list", type=Path, default=None, metavar="CLIPS.txt",
                   help="a text file with one clip path per line (relative to the file's folder; # comments)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="corpus folder: DIR/<clip>/, DIR/results.csv, DIR/summary.png (created if missing)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://HOST:8786 (default: a local cluster on this machine)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help=f"worker processes of the local cluster, one fit each at a time (default: one per core, "
                        f"{os.cpu_count()} here)")
    p.add_argument("--retry-failed", action="store_true",
                   help="fit again the clips that failed in an earlier run (default: keep their error)")
    add_fit_options(p, corpus=True)
    p.set_defaults(func=run_fit_many)
    return p


def run_fit_many(args: argparse.Namespace) -> int:
    from fitting.corpus import fit_many, read_clip_list

    clips = list(args.clips)
    if args.clip_list is not None:
        clips += read_clip_list(args.clip_list)
    if not clips:
        raise JaxlipsError("no clips: give CLIP paths or --list CLIPS.txt")
    if args.workers is not None and args.workers < 1:
        raise JaxlipsError(f"--workers must be at least 1, got {args.workers}")
    if args.scheduler and args.workers is not None:
        raise JaxlipsError("--workers sets the local cluster's size; with --scheduler the cluster has its own workers")
    import signal

    def terminate(signum, frame):  # a batch system's SIGTERM stops the corpus as Ctrl-C does
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        rows = fit_many(clips, args.out, scheduler=args.scheduler, workers=args.workers,
                        retry_failed=args.retry_failed, **clip_options(args))
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0 if all(r["status"] != "failed" for r in rows) else 1
