"""``XLA_FLAGS``: the one XLA CPU option every jaxlips process needs, merged with a process's own.

In jax 0.10 the YNNPACK reduce fusion returns wrong float32 results for multiply-then-reduce over a
middle axis on large arrays (measured here: errors of order 1 at 25,600 elements), and it is slower on
our kernels too: a corpus worker that had lost the option (the Dask nanny sets a worker's environment
after the worker has imported the parent's main module, which imports jaxlips) fitted a coarse 0.6 s
clip in 20.6 s against 12.2 s with it. :data:`YNN_REDUCE_OFF` turns that fusion off.

XLA reads ``XLA_FLAGS`` once, when JAX starts its CPU backend, and stops at a word that is not a
``--flag`` (measured: with ``"--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"`` an
option appended after it was ignored, and the paper mesh's float32 simulations went to NaN): so the
options set here go first.
"""

from __future__ import annotations

__all__ = ["YNN_REDUCE_OFF", "ONE_THREAD", "merged"]

#: Turns off the YNNPACK reduce fusion (see the module's docstring).
YNN_REDUCE_OFF = "--xla_cpu_experimental_ynn_fusion_type=-reduce"
#: XLA's own Eigen thread pool off: one simulation on one thread (a corpus worker, a test worker).
ONE_THREAD = "--xla_cpu_multi_thread_eigen=false"


def merged(flags: str | None, *options: str) -> str:
    """``flags`` with :data:`YNN_REDUCE_OFF` and each of ``options`` (``--name=value``) put first, each
    unless ``flags`` already sets that option (a user's own value wins)."""
    flags = (flags or "").strip()
    front = [o for o in (YNN_REDUCE_OFF, *options) if o.split("=", 1)[0].removeprefix("--") not in flags]
    return " ".join(front + ([flags] if flags else []))
