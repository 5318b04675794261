"""A corpus fit with Dask: rows for good and bad clips, a killed worker, reruns that do only what is missing."""

from __future__ import annotations

import csv
import os
import signal
import threading
import time

import pytest

import fitting
from fitting.orchestrate import is_complete
from fitting.corpus import clip_names, fit_many, population, read_clip_list

#: a fit of two parameters in one LM step on the coarse mesh: cheap, but every part of the corpus runs
#: (the error bars' renders of the fitted mouth are tested with the fit: tests/fitting/test_problem_fit.py)
OPTIONS = dict(names=("glue_strength", "evaporation_rate"), window=(0.0, None), max_steps=1, search=False,
               nonsticky=False, systematic=False)
TRUTHS = ({"glue_strength": 0.08, "evaporation_rate": 100.0}, {"glue_strength": 0.1, "evaporation_rate": 60.0})


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    """Two short synthetic videos (0.6 s, coarse mesh) and one file that is not a video."""
    d = tmp_path_factory.mktemp("clips")
    good = []
    for i, truth in enumerate(TRUTHS):
        path = d / f"speaker{i}.mp4"
        fitting.synthetic_video(truth=truth, duration=0.6, video=path)
        good.append(str(path))
    bad = d / "broken.mp4"
    bad.write_text("not a video")
    return good, str(bad)


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    from dask.distributed import Client, LocalCluster

    from fitting.corpus import WORKER_ENV

    # one compilation cache for the module's fits (fit_many's default is one per corpus folder). One
    # worker: the suite's worker pins it to one core, where two workers compiled the same programs side
    # by side (the module 77.5 s with two workers, 44.6 s with one, one core, one after the other); the
    # killed worker's nanny starts a new one, which runs the clip again
    env = {**WORKER_ENV, "JAX_COMPILATION_CACHE_DIR": str(tmp_path_factory.mktemp("xla-cache"))}
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, env=env, dashboard_address=None)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_xla_flags_merge_keeps_a_users_own_value():
    from jaxlips.xla_flags import ONE_THREAD, YNN_REDUCE_OFF, merged

    assert merged(None, ONE_THREAD) == f"{YNN_REDUCE_OFF} {ONE_THREAD}"
    assert merged("--xla_cpu_multi_thread_eigen=true", ONE_THREAD) == f"{YNN_REDUCE_OFF} --xla_cpu_multi_thread_eigen=true"
    assert merged("--xla_cpu_experimental_ynn_fusion_type=none", ONE_THREAD) == (
        f"{ONE_THREAD} --xla_cpu_experimental_ynn_fusion_type=none")
    assert merged(merged(None, ONE_THREAD), ONE_THREAD) == merged(None, ONE_THREAD)  # idempotent


def test_a_local_worker_started_by_a_jaxlips_main_keeps_the_fusion_workaround(tmp_path):
    """Regression: the Dask nanny sets a worker's environment after the worker process has imported
    the parent's main module; ``jaxlips fit-many``'s imports jaxlips, which had put the YNNPACK
    workaround into XLA_FLAGS, and the nanny's ``env=WORKER_ENV`` replaced it (the workers then ran
    without it: a coarse clip's fit 25.6 s against 12.5 s, and float32 wrong on large meshes). A task
    must see both options, before and after :func:`fitting.corpus.worker_environment`."""
    import json
    import subprocess
    import sys

    from jaxlips.xla_flags import ONE_THREAD, YNN_REDUCE_OFF

    script = tmp_path / "main.py"  # a main module of its own: a worker process imports it, as fit-many's
    script.write_text(
        "import json, os\n"
        "import jaxlips  # noqa: F401  (as the jaxlips command's main module does)\n"
        "from fitting.corpus import WORKER_ENV, worker_environment\n"
        "def flags():\n"
        "    return os.environ['XLA_FLAGS']\n"
        "if __name__ == '__main__':\n"
        "    from dask.distributed import Client, LocalCluster\n"
        "    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, env=WORKER_ENV,\n"
        "                      dashboard_address=None) as cluster, Client(cluster) as c:\n"
        "        print(json.dumps([c.submit(flags, pure=False).result(),\n"
        "                          c.submit(worker_environment, pure=False).result()['XLA_FLAGS']]))\n"
    )
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    for flags in json.loads(done.stdout.strip().splitlines()[-1]):
        assert flags.split()[:2] == [YNN_REDUCE_OFF, ONE_THREAD], flags


def _csv_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_clip_names_are_distinct_and_the_list_file_is_read(tmp_path):
    assert clip_names(["a/x.mp4", "b/x.mp4", "c/y.mp4"]) == ["a_x", "b_x", "y"]
    lst = tmp_path / "clips.txt"
    lst.write_text("# corpus\nv1.mp4\n\n/abs/v2.mp4  # absolute\n")
    assert read_clip_list(lst) == [str(tmp_path / "v1.mp4"), "/abs/v2.mp4"]


def test_population_consistency_is_a_chi_square_about_the_weighted_mean():
    rows = [{"status": "fitted", "converged": True, "g": v, "g_stderr": 1.0} for v in (1.0, 3.0)]
    pop = population(rows, "g")
    assert pop["weighted_mean"] == pytest.approx(2.0) and pop["chi2"] == pytest.approx(2.0) and pop["dof"] == 1


def _fit_many_killing_a_worker(client, clips, out):
    """fit_many in a thread; once a worker is running a good clip, that worker process is killed."""
    result = {}

    def run():
        result["rows"] = fit_many(clips, out, client=client, progress=False, **OPTIONS)

    thread = threading.Thread(target=run)
    thread.start()
    pids = client.run(os.getpid)
    killed = None
    deadline = time.monotonic() + 300
    while killed is None and time.monotonic() < deadline and thread.is_alive():
        busy = [w for w, keys in client.processing().items() if any("speaker" in str(k) for k in keys)]
        if busy:
            time.sleep(2.0)  # mid-fit: the worker has started the clip (imports, compiling, simulating)
            if client.processing().get(busy[0]):
                os.kill(pids[busy[0]], signal.SIGKILL)
                killed = busy[0]
        time.sleep(0.2)
    thread.join(timeout=900)
    assert killed is not None, "no worker was seen running a good clip"
    return result["rows"]


def test_corpus_with_a_killed_worker_then_reruns(clips, client, tmp_path):
    """3 clips (2 good, 1 unreadable), the worker killed mid-fit (its nanny starts another): 3 rows, both good clips
    complete; a rerun after completion submits nothing; after an interruption, only the clip whose
    result is missing."""
    good, bad = clips
    out = tmp_path / "corpus"
    rows = _fit_many_killing_a_worker(client, good + [bad], out)
    assert [r["clip"] for r in rows] == ["speaker0", "speaker1", "broken"]
    assert [r["status"] for r in rows] == ["fitted", "fitted", "failed"], rows
    assert "cannot open" in rows[2]["error"] and "\n" not in rows[2]["error"]
    for r in rows[:2]:
        assert is_complete(out / r["clip"]) and r["worker"]
        assert r["glue_strength"] > 0 and r["evaporation_rate"] > 0 and r["glue_strength_stderr"] > 0
    assert not [p for p in out.rglob("*") if p.name.startswith(".") and ".xla-cache" not in p.parts], \
        "temporary files left behind"
    table = _csv_rows(out / "results.csv")
    assert [t["clip"] for t in table] == ["speaker0", "speaker1", "broken"]
    assert table[2]["status"] == "failed" and table[2]["error"]
    assert (out / "summary.png").stat().st_size > 1000

    # a rerun after completion does no work: nothing is submitted
    def refuse(*a, **k):
        raise AssertionError("a complete corpus submitted work")

    submit = client.submit
    client.submit = refuse
    try:
        again = fit_many(good + [bad], out, client=client, progress=False, **OPTIONS)
    finally:
        client.submit = submit
    assert [r["status"] for r in again] == ["done", "done", "failed"]
    assert [r["glue_strength"] for r in again[:2]] == [r["glue_strength"] for r in rows[:2]]

    # after an interruption (one clip's result missing: here the unreadable clip's, which is quick to
    # redo) a rerun submits only that clip, and leaves the complete ones as they are
    stamps = {c: (out / c / "params.json").stat().st_mtime_ns for c in ("speaker0", "speaker1")}
    for f in (out / "broken").iterdir():
        f.unlink()
    submitted = []

    def counting(fn, clip, *a, **k):
        submitted.append(clip)
        return submit(fn, clip, *a, **k)

    client.submit = counting
    try:
        third = fit_many(good + [bad], out, client=client, progress=False, **OPTIONS)
    finally:
        client.submit = submit
    assert submitted == [bad]
    assert [r["status"] for r in third] == ["done", "done", "failed"]
    assert (out / "broken" / "failed.json").is_file()
    assert {c: (out / c / "params.json").stat().st_mtime_ns for c in stamps} == stamps


def test_ctrl_c_leaves_only_complete_results(clips, client, tmp_path, monkeypatch):
    """Ctrl-C after the first clip's row: the interrupt reaches the caller, results.csv holds that row
    only, and no clip folder holds a partial result."""
    import dask.distributed

    good, bad = clips
    real = dask.distributed.as_completed

    def interrupted(futures):  # Ctrl-C as soon as the first row has been taken
        for fut in real(futures):
            yield fut
            raise KeyboardInterrupt

    monkeypatch.setattr(dask.distributed, "as_completed", interrupted)
    out = tmp_path / "interrupted"
    with pytest.raises(KeyboardInterrupt):
        fit_many([bad, good[0]], out, client=client, progress=False, **OPTIONS)
    table = _csv_rows(out / "results.csv")
    assert len(table) == 1 and table[0]["clip"] in ("broken", "speaker0")
    for d in (out / "broken", out / "speaker0"):
        if d.exists():
            assert is_complete(d) or (d / "failed.json").is_file() or not any(d.iterdir())
