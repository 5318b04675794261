"""Test configuration: float64 on, and one helper to reach the shared reference data."""

from __future__ import annotations

import os
import shutil
import tempfile

# One persistent XLA compilation cache for the whole test session, shared by the xdist workers and by
# the processes the tests start (the notebook's kernel, the commands): the same coarse-mesh
# simulations and Jacobians are compiled once instead of once per process (a 4 s compile of a
# 0.3 s run is then read back in 0.5 s). A new, empty folder per session; removed at its end.
_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxlips-test-xla-cache-")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

# Several xdist workers share the cores: each runs XLA, OpenMP and BLAS on one thread, as a corpus worker
# does (``fitting.corpus.WORKER_ENV``; set before jax starts its backend, inherited by the processes the
# tests start). Measured on 2 cores, 4 of the longest modules on 2 workers: 191.7 s against 208.4 s.
# The thread limits are WORKER_ENV's, written here because importing fitting would load numpy's BLAS
# (which reads its thread count once, at load) before they are set.
if os.environ.get("PYTEST_XDIST_WORKER"):
    for _k, _v in (("OMP_NUM_THREADS", "1"), ("OPENBLAS_NUM_THREADS", "1"), ("MKL_NUM_THREADS", "1")):
        os.environ.setdefault(_k, _v)
    from jaxlips.xla_flags import ONE_THREAD, merged  # (imports neither numpy nor jax)

    os.environ["XLA_FLAGS"] = merged(os.environ.get("XLA_FLAGS"), ONE_THREAD)
    # ... and each worker on a core of its own (inherited by the processes it starts). XLA's CPU client
    # sizes its thread pool by the cores the process may use, and with the flag above those threads
    # still take turns running the simulation's loop: measured, 10 coarse 1 s simulations in one
    # process took 2.9 s of wall and 5.1 s of CPU unpinned, 2.15 s and 2.15 s pinned to one core; two
    # such processes side by side, unpinned, slowed each other 1.75x.
    _cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    _worker = os.environ["PYTEST_XDIST_WORKER"].removeprefix("gw")
    if len(_cores) > 1 and _worker.isdigit():
        os.sched_setaffinity(0, {_cores[int(_worker) % len(_cores)]})

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)

from jaxlips.shared_data import shared_path  # noqa: E402

#: XLA's classic CPU emitters for the programs the tests compile in their own processes (not for the
#: processes they start). Why: the in-process tests spend most of their time compiling (test_problem_fit:
#: 57 of its 100 s in XLA), and the classic emitters compile 1.5-2x faster (a float64 residual Jacobian
#: 12.5 -> 6.3-8.6 s) and run float64 as fast (0.43-0.50 against 0.50-0.54 s), float32 ~30 % slower.
#: Measured on 7 of the longest in-process modules (90 tests, one process each, side by side on the two
#: cores, then swapped): 424 and 437 s of CPU with the product's emitters, 341 and 348 s with these.
#: What a user runs is still tested as it runs: the environment is given back after the backend has read
#: it, so the commands, the README's and the notebook's fits and the corpus' workers the tests start
#: compile with the product's emitters, and tests/test_codegen.py checks that the two agree.
#: ``JAXLIPS_TEST_EMITTERS=product`` runs the in-process tests with the product's emitters too.
CLASSIC_EMITTERS = "--xla_cpu_use_fusion_emitters=false"
_CLASSIC = os.environ.get("JAXLIPS_TEST_EMITTERS", "classic") == "classic"
if _CLASSIC:
    _flags = os.environ.get("XLA_FLAGS", "")  # with jaxlips' own (imported above)
    os.environ["XLA_FLAGS"] = f"{_flags} {CLASSIC_EMITTERS}".strip()
    jax.devices()  # the CPU backend reads XLA_FLAGS now, once
    os.environ["XLA_FLAGS"] = _flags

#: The modules that take longest, longest first (measured: ``pytest --durations`` on 2 cores, the seconds
#: each module's tests took on their worker, session 25, in place and from a clean clone: the notebook
#: 96-117, the preset video 115-120, the README's fit 91-115, the recovery fits 80-86, then 37-60 each for
#: the problem, time-step, search, saliva-scene and corpus modules). They are handed out first, one module
#: per worker (pytest-xdist's loadfile), so the short modules fill in at the end: longest-first list
#: scheduling.
LONG_MODULES = (
    "test_notebook.py", "test_preset_video_fit.py", "test_readme_fit.py", "test_fitting_recovery.py",
    "test_problem_fit.py", "test_timestep.py", "test_search.py", "test_saliva_scene.py", "test_corpus.py",
    "test_whole_clip.py", "test_inner_lip.py", "test_glue_profile_fit.py", "test_render_scenarios.py",
    "test_codegen.py", "test_render.py", "test_niftysim_reference.py",
)


def pytest_unconfigure(config):
    if _OWN_CACHE and not os.environ.get("PYTEST_XDIST_WORKER"):  # the session's own process made it
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONG_MODULES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: the rest keep their order


def _need_shared(*parts: str):
    """Path to a shared file; a missing file skips the test locally and fails it under CI=true."""
    path = shared_path(*parts)
    if not path.exists():
        msg = f"shared data missing: {path} (set $JAXLIPS_SHARED or place shared/ beside the repo)"
        if os.environ.get("CI", "").lower() in {"1", "true", "yes"}:
            pytest.fail(msg)
        pytest.skip(msg)
    return path


@pytest.fixture
def in_process_xla_flags():
    """The XLA option this process's programs compile with and the processes it starts do not."""
    return CLASSIC_EMITTERS if _CLASSIC else None


@pytest.fixture
def shared():
    """``shared("reference", "niftysim", "models", "x.xml")`` -> Path, see ``_need_shared``."""
    return _need_shared
