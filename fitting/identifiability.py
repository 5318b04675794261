"""What a fit did not determine: parameters whose error bars span their value, and pairs that the clip
cannot tell apart, with the combination of the two that it does fix.

A break at one instant measures only the glue's threshold there, g·s(M(t)) with the moisture
M(t) = M₀ − φt: on one opening the glue strength g and the evaporation rate φ move together along
the data's valley, and their correlation comes out near ±1 (the TaL close-up's README window: glue
0.095 ± 590, evaporation 27 ± 4·10⁵ /s, correlation +0.999998). The standard errors then say it
already, but only as numbers; :func:`identifiability` says it in words, for the summary a user reads
and for ``params.json``:

* ``undetermined``: the positive parameters (fitted as logarithms) whose standard error is above
  :data:`UNDETERMINED_RELATIVE` of their value, and any parameter whose error is not finite (the
  others, such as the onset in s, have no scale of their own to hold their error against);
* ``degenerate``: every pair with |correlation| ≥ :data:`DEGENERATE_CORRELATION`; for two positive
  parameters a and b also the product ``a · b^k`` that the clip fixes: in log space the pair's
  marginal covariance Σ (the delta method's se(log x) = se(x)/x, with their correlation) has its
  smallest eigenvalue λ along (u_a, u_b), the normal of the valley along which the two move
  together; ``log a + (u_b/u_a) log b`` (a's exponent scaled to 1) is that direction, its standard
  error √λ/|u_a|, reported as a relative error of the product. The summary names the product only
  where that error is at most :data:`UNDETERMINED_RELATIVE`.

Pure arithmetic on a :class:`~fitting.result.FitResult`'s values, errors and correlation: nothing
is refitted.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

__all__ = ["DEGENERATE_CORRELATION", "UNDETERMINED_RELATIVE", "NO_EFFECT", "MAX_LISTED", "identifiability", "identifiability_lines"]

#: a pair of parameters with |correlation| at least this is reported as not determined separately
DEGENERATE_CORRELATION = 0.99
#: a positive parameter whose standard error exceeds this share of its value is reported as undetermined
#: (±1 in its logarithm: the clip allows anything within a factor e either way)
UNDETERMINED_RELATIVE = 1.0
#: a Jacobian column below this share of the largest is "no effect" (float32 residuals: ~1e-7 of a column is noise)
NO_EFFECT = 1e-6
#: pairs named in the summary at most (a whole clip's activation knots can make many; params.json has all)
MAX_LISTED = 6


def _best_combination(a: float, b: float, se_a: float, se_b: float, rho: float) -> dict | None:
    """The product a · b^k of smallest relative error (see the module doc); None if undefined."""
    sa, sb = se_a / a, se_b / b  # se(log a), se(log b)
    if not (np.isfinite(sa) and np.isfinite(sb) and np.isfinite(rho)) or sa <= 0 or sb <= 0:
        return None
    cov = np.array([[sa * sa, rho * sa * sb], [rho * sa * sb, sb * sb]])
    lam, vec = np.linalg.eigh(cov)  # ascending
    u = vec[:, 0]
    if abs(u[0]) < 1e-12:
        return None
    k = float(u[1] / u[0])
    return {"exponent": k, "value": float(a * b**k), "relative_stderr": float(np.sqrt(max(lam[0], 0.0)) / abs(u[0]))}


def identifiability(names: Sequence[str], values: Mapping[str, float], stderr: Mapping[str, float],
                    correlation: np.ndarray, positive: Callable[[str], bool], jacobian: np.ndarray | None = None) -> dict:
    """``{"undetermined": [name, ...], "no_effect": [name, ...], "degenerate": [{"parameters": [a, b],
    "correlation": r, "combination": {"exponent": k, "value": a·b^k, "relative_stderr": s} or None},
    ...]}`` (module doc); ``positive(name)``: whether the parameter is fitted as its logarithm;
    ``jacobian`` (R, P), the residuals' at the end (optional): ``no_effect`` lists the parameters whose
    column is zero there (the curves do not move with them at all: their error is infinite)."""
    corr = np.asarray(correlation, float)
    no_effect = []
    if jacobian is not None and np.ndim(jacobian) == 2 and np.shape(jacobian)[1] == len(names):
        norms = np.linalg.norm(np.asarray(jacobian, float), axis=0)
        no_effect = [n for n, c in zip(names, norms) if not c > NO_EFFECT * max(float(norms.max()), 1e-300)]
    undetermined = []
    for n in names:
        v, s = float(values[n]), float(stderr[n])
        if not np.isfinite(s) or (positive(n) and s > UNDETERMINED_RELATIVE * abs(v)):
            undetermined.append(n)
    degenerate = []
    if corr.shape != (len(names), len(names)):
        corr = np.full((len(names), len(names)), np.nan)
    for i, a in enumerate(names):
        for j in range(i + 1, len(names)):
            b = names[j]
            r = float(corr[i, j])
            if not (np.isfinite(r) and abs(r) >= DEGENERATE_CORRELATION):
                continue
            combo = None
            if positive(a) and positive(b) and values[a] > 0 and values[b] > 0:
                combo = _best_combination(float(values[a]), float(values[b]), float(stderr[a]), float(stderr[b]), r)
            degenerate.append({"parameters": [a, b], "correlation": r, "combination": combo})
    return {"undetermined": undetermined, "no_effect": no_effect, "degenerate": degenerate}


def identifiability_lines(report: dict) -> list[str]:
    """The report as lines for a fit's summary (none when everything is determined): the
    undetermined parameters, the pairs not told apart, and each pair's best product where that is
    determined (relative error at most :data:`UNDETERMINED_RELATIVE`)."""
    lines = []
    if report["undetermined"]:
        lines.append("  not determined by this clip (standard error beyond the value): "
                     + ", ".join(report["undetermined"]))
    if report.get("no_effect"):
        lines.append("  no effect at all on the fitted curves at these values (a zero Jacobian column; for the saliva: "
                     "it never breaks in the window, or is broken from its start): " + ", ".join(report["no_effect"]))
    pairs = report["degenerate"]
    if pairs:
        more = f" and {len(pairs) - MAX_LISTED} more (params.json)" if len(pairs) > MAX_LISTED else ""
        lines.append(f"  not told apart (|correlation| >= {DEGENERATE_CORRELATION:g}): " + ", ".join(
            f"{d['parameters'][0]}/{d['parameters'][1]} {d['correlation']:+.4f}" for d in pairs[:MAX_LISTED]) + more)
    for d in report["degenerate"]:
        c = d["combination"]
        if c is not None and c["relative_stderr"] <= UNDETERMINED_RELATIVE:
            a, b = d["parameters"]
            lines.append(f"  the clip fixes {a} * {b}^{c['exponent']:.3g} = {c['value']:.4g} "
                         f"± {100 * c['relative_stderr']:.2g} %")
    if any(set(d["parameters"]) == {"glue_strength", "evaporation_rate"} for d in report["degenerate"]):
        lines.append("  (one opening measures the glue at its moisture only: hold one of the two, leaving it out of "
                     "--fit and giving its value with --start, or fit more openings, --whole-clip)")
    return lines
