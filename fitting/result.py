"""The outcome of a fit: values, uncertainties, convergence, cost and the curves, saveable."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from jaxlips.io.json_file import jsonable
from jaxlips.lips.parameters import is_positive

from .identifiability import identifiability, identifiability_lines
from .target import FITTED_METRICS

__all__ = ["FitResult", "RENDER_SUFFIX"]

#: how params.json names each covariance method (fitting.covariance)
_METHOD_TEXT = {
    "ar1": "ar1: sandwich with the residuals of each metric an AR(1) process in time, correlated across "
           "metrics (fitting.covariance)",
    "hac": "hac: Newey-West sandwich over the frames' autocorrelated residuals (Bartlett kernel, Andrews "
           "bandwidth; fitting.covariance)",
    "gauss-newton": "gauss-newton: s^2 (J^T J)^-1, independent residuals (fitting.covariance)",
}

#: the suffix of a method whose error bars add the measurement's systematic term (fitting.systematic)
RENDER_SUFFIX = "+render"


def _method_text(method: str, renders: int | None) -> str:
    base = method.removesuffix(RENDER_SUFFIX)
    text = _METHOD_TEXT.get(base, base)
    if method.endswith(RENDER_SUFFIX):
        text += (f"; plus the measurement's systematic error, from {renders} renders of the fitted mouth measured "
                 "the same way (fitting.systematic)")
    return text


@dataclass
class FitResult:
    """Result of :func:`fitting.fit`.

    Attributes:
        names: fitted parameters. values, start: natural values at the end and at the start.
        stderr: standard errors by ``stderr_method`` (:mod:`fitting.covariance`: the
            Newey–West sandwich by default), mapped to natural units (delta method:
            se(x) = x · se(log x) for log-fitted ones).
        correlation: (P, P) correlation matrix of the fitted parameters.
        converged: whether Levenberg–Marquardt met its tolerances. message: optimistix's result.
        iterations: LM steps taken. n_residual_evals / n_jacobian_evals: simulations run (a Jacobian is
            one batched forward-mode run with P tangents; the residual evaluations are the start, the
            start search's points and LM's trials after a rejected step, which need no Jacobian).
        wall_time: seconds. loss, start_loss: ½ Σ r² at the end and at the start.
        t: (T,) target times. target, fitted, start_curves: (3, T) area, width, height curves.
        residuals: (3T,) weighted residuals at the end. jacobian: (3T, P) their Jacobian w.r.t. the
            unknowns there (log values for the positive parameters). stderr_method: the covariance
            method of ``stderr``. history: one dict per LM iteration.
    """

    names: tuple[str, ...]
    values: dict[str, float]
    start: dict[str, float]
    stderr: dict[str, float]
    correlation: np.ndarray
    converged: bool
    message: str
    iterations: int
    n_residual_evals: int
    n_jacobian_evals: int
    wall_time: float
    loss: float
    start_loss: float
    t: np.ndarray
    target: np.ndarray
    fitted: np.ndarray
    start_curves: np.ndarray
    residuals: np.ndarray
    jacobian: np.ndarray | None = None
    stderr_method: str = "hac"
    history: list[dict] = field(default_factory=list)
    extra: dict = field(default_factory=dict)

    @property
    def n_simulations(self) -> int:
        return self.n_residual_evals + self.n_jacobian_evals

    def l2(self, which: str = "fitted") -> dict[str, float]:
        """L2 distance (√Σ over frames of squared differences) between the target and the fitted (or
        start) curve, per metric."""
        curves = self.fitted if which == "fitted" else self.start_curves
        return {m: float(np.sqrt(np.sum((curves[i] - self.target[i]) ** 2))) for i, m in enumerate(FITTED_METRICS)}

    def to_dict(self) -> dict:
        out = {}
        for n in self.names:
            out[n] = self.values[n]
            out[f"{n}_stderr"] = self.stderr[n]
        out.update(
            parameters=list(self.names),
            start=self.start,
            stderr_method=_method_text(self.stderr_method, self.extra.get("systematic_renders")),
            correlation=np.asarray(self.correlation).tolist(),
            converged=self.converged,
            message=self.message,
            iterations=self.iterations,
            simulations=self.n_simulations,
            residual_evaluations=self.n_residual_evals,
            jacobian_evaluations=self.n_jacobian_evals,
            wall_time_s=self.wall_time,
            loss=self.loss,
            start_loss=self.start_loss,
            l2_fitted=self.l2("fitted"),
            l2_start=self.l2("start"),
            history=self.history,
            identifiability=self.identifiability(),
        )
        out.update(self.extra)
        return out

    def summary(self) -> str:
        lines = [
            f"{'converged' if self.converged else 'NOT converged'} ({self.message}) after {self.iterations} "
            f"iterations, {self.n_simulations} simulations, {self.wall_time:.1f} s; loss {self.start_loss:.4g} -> {self.loss:.4g}"
        ]
        for n in self.names:
            lines.append(f"  {n:17s} = {self.values[n]:.6g} ± {self.stderr[n]:.2g}   (start {self.start[n]:.6g})")
        return "\n".join(lines + identifiability_lines(self.identifiability()))

    def identifiability(self) -> dict:
        """What the clip did not determine (:func:`fitting.identifiability.identifiability`)."""
        return identifiability(self.names, self.values, self.stderr, self.correlation, is_positive, self.jacobian)

    def write_json(self, path: str | os.PathLike) -> None:
        from jaxlips.io.atomic import atomic_open

        path = Path(path)
        with atomic_open(path, "w") as fh:
            json.dump(jsonable(self.to_dict()), fh, indent=1)

    def write_csv(self, path: str | os.PathLike, nonsticky: np.ndarray | None = None) -> None:
        """Columns t, target_<m>, fitted_<m>, start_<m> (and nonsticky_<m>) for m in area, width, height."""
        from jaxlips.io.atomic import atomic_open

        cols = {"t": self.t}
        for i, m in enumerate(FITTED_METRICS):
            cols[f"target_{m}"] = self.target[i]
            cols[f"fitted_{m}"] = self.fitted[i]
            cols[f"start_{m}"] = self.start_curves[i]
            if nonsticky is not None:
                cols[f"nonsticky_{m}"] = nonsticky[i]
        with atomic_open(Path(path), "w") as fh:
            fh.write(",".join(cols) + "\n")
            for row in zip(*cols.values()):
                fh.write(",".join(f"{float(v):.9g}" for v in row) + "\n")


