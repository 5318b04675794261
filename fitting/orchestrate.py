"""A whole fit, composed: of a problem (:func:`fit`) and of a clip, end to end (:func:`fit_clip`).

:func:`fit` runs the parts in turn: :func:`~fitting.problem.start_values` and
:func:`~fitting.problem.unknowns` (the start), :func:`~fitting.search.search_start` (a log grid of
the saliva parameters), :class:`~fitting.solver.LevenbergMarquardt` stepped by
:func:`~fitting.solver.least_squares` with the forward-mode Jacobian (:func:`~fitting.jacobian.residuals_and_jacobian`), then
:func:`~fitting.covariance.standard_errors`, packed into a :class:`~fitting.result.FitResult`.

:func:`fit_clip` is what ``jaxlips fit`` runs and what :func:`fitting.corpus.fit_many` runs on each
clip of a corpus: the curves from the video, the window, :func:`fit`, the non-sticky comparison and
the output files. With no ``source`` it fits the built-in synthetic mouth (the demo: known
parameters, a start 2× off in glue strength and evaporation rate). On a video (or a curves CSV) with
no ``window``, the window is the clip's first opening (:func:`fitting.window.opening_window`) and the
start onset is aligned to it (:func:`fitting.window.aligned_onset`). Outputs (``out``):
``params.json``, ``curves.csv``, ``fit.png`` (and ``fitted.mp4`` with ``video``), written into a
temporary folder beside ``out`` and moved in only when every file is complete, ``params.json`` last,
so its presence marks a complete result (:func:`is_complete`).
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from jaxlips.lips.muscles import DEFAULT_RISE
from jaxlips.lips.parameters import PARAMETER_INFO, base_name, flat_names, is_positive

from .covariance import DEFAULT_METHOD, METHODS, standard_errors
from .errors import FitError
from .identifiability import NO_EFFECT
from .jacobian import residuals_and_jacobian
from .problem import FitProblem, loss as point_loss, residuals, simulated_curves, start_values, unknowns, values_of
from .result import FitResult
from .search import search_candidates, valley_search
from .solver import LevenbergMarquardt, final_residuals_and_jacobian, least_squares, solve_message, termination_norm

__all__ = ["fit", "fit_clip", "write_outputs", "measurement_record", "is_complete", "NONSTICKY_MAX_STEPS", "NONSTICKY_TOLERANCE", "NONSTICKY_NUISANCES", "OUTPUT_FILES", "DEFAULT_STARTS", "SAME_START",
           "DEFAULT_BLUR", "REFINE_BLURS", "REFINE_STAGE_RATIO", "POLISH_BLUR", "POLISH_UNDETERMINED"]


#: LM runs of a fit with a start search (from the search's best distinct points, see :func:`fit`)
DEFAULT_STARTS = 3
#: Two LM starts within this of each other in every unknown (log values; the onset in s) are one start
#: (:func:`fit` runs it once): far below the fit's tolerance of 1e-3, above float round-off of a value
#: sent through its natural units and back.
SAME_START = 1e-6
#: :func:`_lm_runs`: start losses this close (relative) count as the same start for a run whose
#: differing unknowns had no effect (their end's Jacobian columns below
#: :data:`fitting.identifiability.NO_EFFECT` of the largest, as the summary's "no effect" says)
IDLE_LOSS = 1e-9
#: σ (frames) of the coarse stage's smoothing of the curves over time (see :func:`fit`)
DEFAULT_BLUR = 2.0
#: σ (frames) of the stages between the coarse one and the curves as measured, for the hard switch's
#: event law (see :func:`fit`; :func:`fit_clip` on a video)
REFINE_BLURS = (1.0, 0.5)


def _interp_curves(problem: FitProblem, y) -> np.ndarray:
    # the residuals' program (with the count row when the fit has one), not a second one without it
    times, curves = simulated_curves(problem, y, count=problem.count_weight > 0)
    return np.stack([np.interp(np.asarray(problem.t), np.asarray(times), np.asarray(c)) for c in curves[:3]])


def _brief(values: dict) -> str:
    """Parameters for a progress line: the scalars, and an array parameter by its range."""
    scalars = {n: v for n, v in values.items() if "[" not in n}
    arrays: dict[str, list[float]] = {}
    for n, v in values.items():
        if "[" in n:
            arrays.setdefault(base_name(n), []).append(v)
    return ", ".join([f"{n}={v:.5g}" for n, v in scalars.items()]
                     + [f"{n}: {len(v)} knots in [{min(v):.3g}, {max(v):.3g}]" for n, v in arrays.items()])


def _print_progress(entry: dict) -> None:
    pars = _brief({n: v for n, v in entry.items() if n not in ("iteration", "loss", "step_size")})
    print(f"  iter {entry['iteration']:3d}  loss {entry['loss']:.6e}  step size {entry['step_size']:.3g}  {pars}",
          file=sys.stderr, flush=True)


def _lm_runs(problem, candidates, solver, max_steps, n_search, progress, history_of, on_step,
             label: str = "loss", give_up_ratio: float | None = None, broyden: int = 0) -> list[dict]:
    """Levenberg–Marquardt from each (unknowns, loss) candidate; the runs that stayed finite, each with
    its solution, end, residuals, Jacobian there, loss and its iterations' history.

    ``give_up_ratio``: a run is abandoned after a rejected step (its trust region shrinking: near a
    minimum) whose loss is still above this factor times the lowest end of the runs before it.

    A candidate within :data:`SAME_START` of an earlier one (every unknown) is not run again: LM is
    deterministic, so its run would repeat the earlier one. Such twins came from the search's
    candidates and their realigned copies (an aligned candidate realigned onto itself; measured on the
    README's TaL fit, 4 of its 12 LM runs, with the refine stages' runs of those), and come from runs
    of a stage that end at the same point, refined in the next stage.

    Nor is a candidate that differs from an earlier run's start only in unknowns that had no effect on
    that run: the same start loss (within :data:`IDLE_LOSS`), and those unknowns' columns of its end's
    Jacobian nil (:data:`~fitting.identifiability.NO_EFFECT`) (the saliva broken from its start, or never broken, in the window). LM moves only the
    unknowns that act, so its run would repeat the earlier one with those left where they started,
    at the same loss. Measured on tal80dlc 048_aud's first opening (``jaxlips fit … --box auto
    --no-nonsticky --no-systematic``, side by side on one core each), where glue strength and
    evaporation rate do not act (the summary says "no effect"): 182 iterations, 369 simulations,
    166.5 s before, 117, 258 and 114.3 s with this rule, to the same end (loss 4.612, every value the
    same)."""
    runs, tried = [], []
    for k, (y_start, start_loss) in enumerate(candidates):
        flat = np.concatenate([np.ravel(np.asarray(v, np.float64)) for v in jax.tree_util.tree_leaves(y_start)])
        twin = next((j for j, f, _, _ in tried if f.shape == flat.shape and np.max(np.abs(f - flat), initial=0.0) <= SAME_START),
                    None)
        if twin is not None:
            if progress is True:
                print(f"  (start {k + 1}/{len(candidates)}: the same point as start {twin + 1}, not run again)",
                      file=sys.stderr, flush=True)
            continue
        idle = _idle_twin(flat, start_loss, tried, y_start)
        if idle is not None:
            if progress is True:
                print(f"  (start {k + 1}/{len(candidates)}: start {idle[0] + 1} but for {', '.join(idle[1])}, which had "
                      "no effect on its run: not run again)", file=sys.stderr, flush=True)
            continue
        tried.append((k, flat, start_loss, None))
        bound = (give_up_ratio or math.inf) * min((r["loss"] for r in runs), default=math.inf)

        history = history_of.new()
        if n_search:
            history.append({"iteration": -1, "loss": start_loss, "step_size": float("nan"), **values_of(y_start)})
            if callable(progress):
                progress(history[-1])
        if progress is True and len(candidates) > 1:
            pars = _brief(values_of(y_start))
            print(f"  Levenberg-Marquardt from start {k + 1}/{len(candidates)} ({label} {start_loss:.6e}): {pars}",
                  file=sys.stderr, flush=True)
        sol = least_squares(residuals, solver, y_start, problem, max_steps=max_steps, on_step=on_step,
                            jacobian=_linearised, broyden=broyden,
                            give_up=lambda e: not e["accepted"] and e["loss"] > bound)  # noqa: B023 (used in this pass)
        if sol.stats["abandoned"] and progress is True:
            print(f"  (given up: loss above {give_up_ratio:g}x the best end so far after a rejected step)",
                  file=sys.stderr, flush=True)
        y = sol.value
        if not all(np.all(np.isfinite(np.asarray(v))) for v in jax.tree_util.tree_leaves(y)):
            if len(candidates) == 1:
                raise FitError(f"the fit diverged (parameters became non-finite: {values_of(y)})")
            continue
        res, jac = final_residuals_and_jacobian(sol)
        if not (np.all(np.isfinite(res)) and np.all(np.isfinite(jac))):
            if len(candidates) == 1:
                raise FitError("the fit diverged: the residuals or their Jacobian are NaN/inf at the end")
            continue
        runs.append(dict(sol=sol, y=y, res=res, jac=jac, history=history, start=values_of(y_start), index=k,
                         loss=0.5 * float(np.sum(np.asarray(res, np.float64) ** 2))))
        tried[-1] = (k, flat, start_loss, np.asarray(jac))
    if not runs:
        raise FitError("the fit diverged from every start (parameters or residuals became non-finite)")
    return runs


def _idle_twin(flat, start_loss, tried, y_start):
    """(index, names) of an earlier run whose start ``flat`` differs from only in unknowns that had no
    effect on it (see :func:`_lm_runs`), or None."""
    if not math.isfinite(start_loss):
        return None
    names = flat_names(y_start)
    for j, f, loss, jac in tried:
        if jac is None or f.shape != flat.shape or jac.shape[1] != flat.shape[0]:
            continue
        if not abs(loss - start_loss) <= IDLE_LOSS * abs(loss):
            continue
        differ = np.abs(f - flat) > SAME_START
        norms = np.linalg.norm(np.asarray(jac, np.float64), axis=0)
        if differ.any() and np.all(norms[differ] <= NO_EFFECT * max(float(norms.max()), 1e-300)):
            return j, [n for n, d in zip(names, differ) if d]
    return None


def _linearised(y, problem):
    """The residuals and their Jacobian at ``y`` (:func:`~fitting.jacobian.residuals_and_jacobian`'s
    compiled program), outside the solver's step (:func:`fitting.solver.least_squares` with
    ``jacobian=``)."""
    return residuals_and_jacobian(problem, y)


#: The fine stage refines only the coarse ends whose loss is within this factor of the best coarse end:
#: an end 10x worse sits in another basin (on the weak-glue recovery clip, (0.05, 160 /s), the end at
#: 28x the best refined to 46x the winner's loss in 6 steps, a fifth of the fit's steps). For the same
#: reason a coarse run is given up once, after a rejected step, its loss is above this factor times an
#: end found before it: it would not be refined (on the (0.12, 60 /s) recovery clip the second and third
#: runs spent 6 and 9 of their 12 and 16 steps at 18x and 75x the first run's end). The fine stage
#: refines the coarse ends best first and gives up a run the same way: LM's loss only falls, and a run
#: whose trust region shrinks at 10x an end already refined is in another basin (on the same clip a
#: fine run from the second coarse end took 16 steps to end at 17.5x the first fine end).
FINE_STAGE_RATIO = 10.0
#: With refining stages (``fit(refine=...)``: the event law's video fits), each stage after the coarse
#: one carries on only the ends within this factor of the best end of the stage before (best first).
#: Measured on three preset videos of ``benchmarks/preset_recovery.py`` (JVP, float32): an end 1.5x
#: worse than the best never became the final winner but cost 37 of the 86 iterations on (0.06, 120 /s)
#: — the winner changed stage once, from an end 1.6x worse, on (0.05, 80 /s), to a point further from
#: the truth (glue +21 %, evaporation +112 %, against +3 % / +34 % from the best end). A run of those
#: stages is given up once its loss is above this factor times an end before it after a rejected step.
REFINE_STAGE_RATIO = 1.5
#: σ (frames) of the curves the valley search of ``fit(polish=True)`` compares.
POLISH_BLUR = 1.0
#: ``fit(polish=True)`` leaves the end as it is when the standard error of the glue strength or the
#: evaporation rate there is beyond this many times its value: the clip does not bound the valley the
#: polish moves in, so a lower point along it says no more than the end (the README's TaL window: ~140x
#: and ~180x, where the polish lowered the loss by 0.2 % in 131 simulations and two LM runs). Ten times
#: :data:`fitting.identifiability.UNDETERMINED_RELATIVE`: weakly determined clips are polished (a
#: (0.11, 30 /s) preset video ended at an evaporation error of 1.6x its value, its loss 0.32 -> 0.05).
POLISH_UNDETERMINED = 10.0


class _History:
    """Where the solver's per-iteration reports go: the current run's list."""

    def __init__(self):
        self.current: list[dict] = []

    def new(self) -> list[dict]:
        self.current = []
        return self.current


def fit(
    problem: FitProblem,
    start: dict[str, float] | None = None,
    *,
    max_steps: int = 30,
    rtol: float = 1e-3,
    atol: float = 1e-3,
    progress: bool | Callable[[dict], None] = True,
    search: bool = True,
    starts: int = DEFAULT_STARTS,
    blur: float = DEFAULT_BLUR,
    refine: tuple[float, ...] = (),
    covariance_method: str = DEFAULT_METHOD,
    realign: Callable[[dict[str, float]], dict[str, float]] | None = None,
    polish: bool = False,
    broyden: int = 0,
    also: tuple[dict[str, float], ...] = (),
) -> FitResult:
    """Fit ``problem.names`` by Levenberg–Marquardt; ``start`` (natural values by name) defaults to
    the scene's values (:func:`~fitting.problem.start_values`).

    ``rtol``/``atol``: optimistix's termination test on θ (log values) and the loss. 1e-3 is ~0.1–0.4 %
    on a parameter, far below its standard error; tighter tolerances chase the float32 noise floor of
    the loss (measured on the synthetic demo: ±1 % of the final loss between neighbouring θ), which
    makes LM reject step after step: the fit then stops once the trial step is within the tolerance
    (:class:`LevenbergMarquardt`). On a real video 1e-2 is enough (its standard errors are tens of
    per cent).

    ``search``: first run a log grid around the start (:func:`~fitting.search.search_candidates`; the
    glue strength and evaporation rate, 0.45x to 2.2x, then 0.82x to 1.22x), then run LM from its
    ``starts`` best distinct points and keep the end with the lowest loss. Why several: the loss has
    local minima where LM stops and reports success — measured on synthetic clips (4 LM runs from
    random starts within 2x of the truth), ends with 30–60x the best loss, 13–23 % off in glue
    strength, while the best end was within 2 % — so one start lands in a wrong basin on some clips.
    The runs' ends are in ``result.extra["lm_starts"]`` (their losses those of the coarse stage when
    ``blur``); ``iterations`` counts the steps of all.

    ``blur`` (σ in frames, with ``search``): the search and those runs see the curves smoothed over
    time (:func:`~fitting.problem.blur_matrix`, simulated and target alike), then LM on the curves as
    they are runs from each of their ends within :data:`FINE_STAGE_RATIO` of the best coarse loss, and the
    lowest loss of these wins. Why: the zipper opens the mouth column by
    column, so the width steps, and a break moving across a frame time changes the residual at once:
    the loss is rugged on a scale of a few per cent, with small local minima that stop LM. Measured
    on synthetic clips from a start 2× off: (g, φ) = (0.12, 60) came back at (0.119, 41.0) without
    the coarse stage and at (0.119, 59.6) with it; (0.095, 140) at (0.205, 182) and at (0.095, 140).

    ``refine`` (σ in frames, decreasing, below ``blur``): stages between the coarse one and the curves
    as measured, each LM from the ends of the one before within :data:`REFINE_STAGE_RATIO` of its best
    (:data:`REFINE_BLURS` for a fit that breaks
    the saliva by the hard switch's event law, whose loss is piecewise smooth: every break moving
    across a step bends it). Measured on a ``single`` preset video (glue 0.1, evaporation 60 /s,
    :func:`fit_clip`'s defaults): the fine stage from the coarse end (0.0992, 54.5) rejected every
    step and stopped at loss 0.130; with (1, 0.5) it went on to (0.1049, 59.5), loss 0.040 (before the
    inner-lip method's own insets, :data:`fitting.measurement.LIPS_INSET_PX`; with them (0.1023, 58.5)).

    ``realign`` (with ``search``): values → values with nuisances set anew for them (for a video,
    :func:`fitting.fit_clip` re-aligns the onset to the video's first opening, as it did for the
    start): applied to every point of the start search before its loss (one simulation more a point,
    its probe), so that the grid compares the saliva pairs each at its own onset, and LM runs from the
    ``starts`` best distinct aligned points. Why: the grid varies the saliva parameters at one onset,
    and a stronger glue opens the model later, so a point of the grid near the truth can come with an
    onset frames off and a loss above that of a wrong pair. History, measured on ``single`` preset
    videos (``benchmarks/preset_recovery.py``): realigning only the grid's three best points (their
    realigned twins as further LM starts; session 14) took the mean |error| of six from 4.5 to 3.5 %
    (glue) and 17 to 10 % (evaporation). Realigning every grid point (session 19, side by side with
    that rule on twelve pairs, the polish on): within 5 % in both on 9 of 12 against 8 (passes now:
    (0.045, 200) +29/+6.6 → +0.8/−1.2, (0.09, 150) −7.5/−9.5 → +2.0/−0.2; lost: (0.05, 80) +2.6/−0.6 →
    −7.1/−14.5), the truth within 2.5 SE on 12 of 12 against 11 ((0.045, 200): z 2.7 / 2.8), the misses'
    losses lower ((0.13, 160) 0.119 → 0.040, +37/+24 → +9.0/+7.7 %); the README's TaL window to a lower
    loss (0.337 against 0.355) whose error bars no longer bound the two (glue ± 140 %, evaporation
    ± 430 %: one opening does not tell them apart). Cost: the grid's 32 simulations become 64 (its
    probes); side by side on one core each, the (0.12, 90) video's fit took 68.2 s against 48.8 s
    (173 simulations against 117; the whole command 85.6 against 65.6 s).

    ``polish``: after the last stage, a pattern search in the plane of the two saliva parameters'
    logs (:func:`~fitting.search.valley_search`, the nuisances held) from the end on the curves
    smoothed over :data:`POLISH_BLUR` frames; when the point it finds has a lower loss on the curves
    as measured, LM runs from it there, and its end replaces the fit's. Not where the end's standard
    errors do not bound the two (:data:`POLISH_UNDETERMINED`). Why: on one opening of an event-law
    video the loss has a narrow valley along which glue and evaporation trade (d log g / d log φ ≈
    0.26–0.5 along it, ~0.01 wide in log glue), with a bumpy floor where LM stops: the loss at the
    truth is lower than at the end on every such miss, and the end's linearisation does not see the
    valley (its covariance's long axis: 0.18–0.69). Curves smoothed over one frame make the valley
    wider and its floor smoother; the same search on the curves as measured found (0.14, 40 /s) but
    not (0.1, 60): its polls fall on the valley's walls. Measured: ``benchmarks/preset_recovery.py``
    (with it, five of six pairs within 5 % where two were; a scan along the valley's direction after
    it was tried there and not kept: it lowered the loss of three misses, not their errors).

    ``also``: further LM starts (natural values by name over ``start``'s), run after the search's
    (:func:`fit_clip`: a late first opening searched at a moist start also runs from the default
    evaporation, where the lips are dry by then).

    ``broyden``: Broyden updates of the Jacobian between true ones in each LM run
    (:func:`fitting.solver.least_squares`; 0: a forward-mode Jacobian at every accepted step).

    ``covariance_method``: how the standard errors are estimated (:mod:`fitting.covariance`; default
    the autocorrelation-robust sandwich, ``"gauss-newton"`` the plain s² (JᵀJ)⁻¹).

    Progress: one line per iteration on stderr (loss, step size, parameters), or a callable given
    each iteration's dict. A fit that does not converge within ``max_steps`` is returned with
    ``converged=False`` and optimistix's message (``throw=False``); one that produces NaN raises
    :class:`FitError`.
    """
    start = {**start_values(problem), **(start or {})}  # missing start values: the scene's (or defaults)
    # optimistix builds its damping terms in the default float type
    y0 = unknowns(problem, start, jnp.float64 if jax.config.jax_enable_x64 else None)
    for n in problem.names:  # an array parameter (the activation's knots) reported by element
        if np.ndim(start.get(n, 0.0)):
            start.update({f"{n}[{k}]": float(v) for k, v in enumerate(np.ravel(start.pop(n)))})
    report_to = progress if callable(progress) else (_print_progress if progress else None)
    history_of = _History()  # the current LM run's reported iterations

    def on_step(step):
        entry = {"iteration": step["iteration"], "loss": step["loss"], "step_size": step["step_size"],
                 **values_of(step["y"])}
        history_of.current.append(entry)
        if report_to is not None:
            report_to(entry)

    solver = LevenbergMarquardt(rtol=rtol, atol=atol, norm=termination_norm)
    t0 = time.perf_counter()
    start_res = np.asarray(residuals(y0, problem))
    if not np.all(np.isfinite(start_res)):
        raise FitError("the simulation at the start values produced NaN/inf; choose other start values")
    coarse = (dataclasses.replace(problem, blur=jnp.asarray(blur, problem.scene.dtype)) if search and blur > 0
              else problem)
    if coarse is problem:
        known = 0.5 * float(np.sum(start_res.astype(np.float64) ** 2))  # θ0 ran already: not again
    else:
        known = 0.5 * float(np.sum(np.asarray(residuals(y0, coarse), np.float64) ** 2))
    candidates, n_search = [(y0, known)], 0
    if search:
        def search_progress(i, n, loss):
            if progress is True and i % 5 == 0 and i < n:
                print(f"  start search: {i}/{n} simulations", file=sys.stderr, flush=True)

        found, n_search = search_candidates(coarse, y0, progress=search_progress, start_loss=known, k=starts,
                                            realign=realign)
        if found:
            candidates = found
        if n_search and progress is True:
            pars = _brief(values_of(candidates[0][0]))
            print(f"  start search: best of {n_search} simulations  loss {candidates[0][1]:.6e}  {pars}",
                  file=sys.stderr, flush=True)
    for extra in also:  # further LM starts, after the search's (see the docstring)
        y_extra = unknowns(problem, {**values_of(y0), **extra}, jax.tree_util.tree_leaves(y0)[0].dtype)
        candidates = candidates + [(y_extra, 0.5 * float(np.sum(np.asarray(residuals(y_extra, coarse), np.float64) ** 2)))]
        n_search += 1
        if progress is True:
            print(f"  also a start at {_brief(values_of(y_extra))} (loss {candidates[-1][1]:.6e})", file=sys.stderr,
                  flush=True)
    if coarse is not problem and progress is True:
        print(f"  coarse stage: the curves smoothed over {blur:g} frames (the loss's small local minima "
              "smoothed away)", file=sys.stderr, flush=True)
    stages = [dataclasses.replace(problem, blur=jnp.asarray(b, problem.scene.dtype)) for b in refine if 0 < b < blur]
    # an end above ``ratio`` times the best is not refined: a run stuck above it is given up
    ratio = REFINE_STAGE_RATIO if stages else FINE_STAGE_RATIO
    coarse_runs = _lm_runs(coarse, candidates, solver, max_steps, n_search, progress, history_of, on_step,
                           give_up_ratio=ratio if coarse is not problem else None, broyden=broyden)
    fine_runs, refined = [], []
    if coarse is not problem:  # the fine stage: the curves as they are, from every coarse end
        if progress is True:
            print("  fine stage: the curves as measured, from each end of the coarse stage", file=sys.stderr, flush=True)
        best_coarse = min(r["loss"] for r in coarse_runs)
        # the best coarse end first, so that a later run far above its end is given up early
        kept = sorted((r for r in coarse_runs if r["loss"] <= ratio * best_coarse), key=lambda r: r["loss"])
        if progress is True and len(kept) < len(coarse_runs):
            print(f"  ({len(coarse_runs) - len(kept)} coarse end(s) above {ratio:g}x the best coarse loss: "
                  "not refined)", file=sys.stderr, flush=True)
        for k, stage in enumerate(stages + [problem]):
            if progress is True and stage is not problem:
                print(f"  refining: the curves smoothed over {float(stage.blur):g} frames", file=sys.stderr, flush=True)
            elif progress is True and stages:
                print("  refining: the curves as measured", file=sys.stderr, flush=True)
            fine_runs = _lm_runs(stage, [(r["y"], r["loss"]) for r in kept], solver, max_steps, 0, progress,
                                 history_of, on_step, label="its loss in the stage before", give_up_ratio=ratio,
                                 broyden=broyden)
            for f in fine_runs:
                c = kept[f["index"]]  # the run it refines
                f["index"] = c["index"]
                f["history"] = c["history"] + [{**h, "iteration": h["iteration"] + 1000 * (k + 1)} for h in f["history"]]
            if stage is not problem:
                lowest = min(r["loss"] for r in fine_runs)
                kept = sorted((r for r in fine_runs if r["loss"] <= REFINE_STAGE_RATIO * lowest), key=lambda r: r["loss"])
                refined = refined + fine_runs
                if progress is True and len(kept) < len(fine_runs):
                    print(f"  ({len(fine_runs) - len(kept)} end(s) above {REFINE_STAGE_RATIO:g}x the best of this stage: "
                          "not refined further)", file=sys.stderr, flush=True)
    best = min(fine_runs or coarse_runs, key=lambda r: r["loss"])
    polished, n_polish, polish_record = [], 0, []
    if polish:  # the valley search: see the docstring
        best, polished, n_polish, polish_record = _polish(problem, best, solver, max_steps, progress, history_of, on_step,
                                                   offset=1000 * (len(stages) + 2), covariance_method=covariance_method)
    wall = time.perf_counter() - t0
    sol, y, res, jac, history = best["sol"], best["y"], best["res"], best["jac"], best["history"]
    every = coarse_runs + refined + fine_runs + polished
    iterations = sum(int(r["sol"].stats["num_steps"]) for r in every)
    n_jacobians = sum(int(r["sol"].stats["num_jacobians"]) for r in every)
    n_trials = sum(int(r["sol"].stats["num_trials"]) for r in every)
    values = values_of(y)
    stderr, corr = standard_errors(jac, res, flat_names(y), values, is_positive,
                                   method=covariance_method, blocks=problem.num_blocks,
                                   penalty_rows=problem.num_penalty_rows)
    converged = bool(sol.result == optx.RESULTS.successful)
    return FitResult(
        names=flat_names(y),
        values=values,
        start=start,
        stderr=stderr,
        correlation=corr,
        converged=converged,
        message=solve_message(sol),
        iterations=iterations,
        n_residual_evals=1 + n_search + n_polish + n_trials,  # the start, the search's points, LM's trials without Jacobian
        n_jacobian_evals=n_jacobians,  # LM steps that linearised (with the residuals: forward mode)
        wall_time=wall,
        loss=0.5 * float(np.sum(res**2)),
        start_loss=0.5 * float(np.sum(start_res**2)),
        t=np.asarray(problem.t),
        target=np.asarray(problem.target),
        fitted=_interp_curves(problem, y),
        start_curves=_interp_curves(problem, y0),
        residuals=res,
        jacobian=np.asarray(jac),
        stderr_method=covariance_method,
        history=history,
        extra=({"lm_starts": [{"start": r["start"], "values": values_of(r["y"]), "loss": r["loss"],
                               "converged": bool(r["sol"].result == optx.RESULTS.successful)
                                            and not r["sol"].stats["abandoned"],
                               "abandoned": bool(r["sol"].stats["abandoned"])} for r in coarse_runs]}
               if len(coarse_runs) > 1 else {})
        | ({"coarse_stage_blur_frames": float(blur)} if coarse is not problem else {})
        | ({"polish": polish_record} if polish_record else {}),
    )


def _polish(problem, best, solver, max_steps, progress, history_of, on_step, offset, covariance_method):
    """``fit(polish=True)``: from the end ``best`` (a run of :func:`_lm_runs`), the valley search on
    the curves smoothed over :data:`POLISH_BLUR` frames, then LM on the curves as measured from its
    point when that is lower there than the end; nothing where the end's standard errors do not bound
    the two (:data:`POLISH_UNDETERMINED`). Returns (the best run, the LM runs, the number of
    simulations, a record of the step)."""
    say = progress is True
    values = values_of(best["y"])
    stderr, _ = standard_errors(best["jac"], best["res"], flat_names(best["y"]), values, is_positive,
                                method=covariance_method, blocks=problem.num_blocks,
                                penalty_rows=problem.num_penalty_rows)
    loose = [n for n in ("glue_strength", "evaporation_rate")
             if n in values and not stderr[n] <= POLISH_UNDETERMINED * abs(values[n])]
    if loose:
        why = (f"{', '.join(loose)} not bounded at the end (standard error beyond {POLISH_UNDETERMINED:g}x the "
               "value): no polish")
        _say(say, f"  {why}")
        return best, [], 0, [{"step": "skipped", "why": why}]
    smoothed = dataclasses.replace(problem, blur=jnp.asarray(POLISH_BLUR, problem.scene.dtype))
    at_end = point_loss(best["y"], smoothed)
    y_low, low, n = valley_search(smoothed, best["y"], at_end, progress=(
        (lambda k, v: print(f"  valley search: {k} simulations, loss {v:.6e}", file=sys.stderr, flush=True)) if say else None))
    found = point_loss(y_low, problem) if low < at_end else None
    n_sims = n + 1 + (found is not None)
    record = [{"step": "search", "smoothed_frames": POLISH_BLUR, "simulations": n_sims, "end_loss": best["loss"],
               "found_loss": found}]
    if found is None or not found < best["loss"]:
        _say(say, f"  valley search: nothing lower around the end ({n} simulations)")
        return best, [], n_sims, record
    _say(say, f"  valley search (curves smoothed over {POLISH_BLUR:g} frame, {n} simulations): loss "
         f"{best['loss']:.6e} -> {found:.6e}: Levenberg-Marquardt from there")
    run = _lm_runs(problem, [(y_low, found)], solver, max_steps, 0, progress, history_of, on_step, label="its loss")[0]
    run["history"] = best["history"] + [{**h, "iteration": h["iteration"] + offset} for h in run["history"]]
    run["index"] = best["index"]
    return run, [run], n_sims, record


#: what the non-sticky comparison fits of the sticky fit's parameters (its nuisances), or holds with them
NONSTICKY_NUISANCES = ("onset", "muscle_gain", "rise")
#: LM steps at most for the non-sticky comparison fit (the gain and onset only; measured on the demo it
#: ran past 8 minutes with 30 steps, chasing the float32 noise floor of the loss).
NONSTICKY_MAX_STEPS = 10
#: The non-sticky comparison's tolerance at the least (on its log values; the fit's ``tolerance`` if
#: looser). Its result is an L2 ratio printed to two decimals, which a 1 % step of its nuisances does not
#: move. At the fit's 1e-3 the built-in demo's comparison (the gain alone) ran out of its 10 steps at a
#: loss flat to 1e-5 (gain 2.80, 2.75, 2.76) and was reported as not converged.
NONSTICKY_TOLERANCE = 1e-2
#: What a fit writes into its output folder (``params.json`` last).
OUTPUT_FILES = ("curves.csv", "fit.png", "params.json")


def is_complete(out: str | Path) -> bool:
    """Whether ``out`` holds a complete fit result (a ``params.json`` that parses, with its parameters'
    values and the convergence flag)."""
    import json

    p = Path(out) / "params.json"
    try:
        doc = json.loads(p.read_text())
    except (OSError, ValueError):
        return False
    return (isinstance(doc, dict) and isinstance(doc.get("parameters"), list) and "converged" in doc
            and all(n in doc for n in doc["parameters"]))


def _say(progress: bool, text: str) -> None:
    if progress:
        print(text, file=sys.stderr, flush=True)


def fit_clip(
    source: str | Path | None = None,
    out: str | Path | None = None,
    *,
    scenario: str = "single",
    resolution: str = "coarse",
    names: tuple[str, ...] | None = None,
    start: dict[str, float] | None = None,
    box="auto",
    method: str | None = None,
    threshold="auto",
    teeth: bool = False,
    hull: bool = False,
    window: tuple[float, float | None] | None = None,
    rise: float | None = None,
    dt_max: float | None = None,
    max_steps: int = 30,
    tolerance: float = 1e-3,
    search: bool = True,
    nonsticky: bool = True,
    dtype: str = "float32",
    video: bool = False,
    progress: bool = True,
    extra: dict | None = None,
    truth: dict[str, float] | None = None,
    stderr_method: str = DEFAULT_METHOD,
    systematic: bool = True,
    starts: int = DEFAULT_STARTS,
    whole_clip: bool = False,
    glue_profile: int = 0,
    symmetric: bool = False,
    event: bool | None = None,
):
    """Fit one clip; returns the :class:`~fitting.result.FitResult` (its ``extra`` holds the window,
    the non-sticky comparison, the truth of the demo and the wall time).

    Args:
        source: a video, a curves CSV from ``jaxlips extract``, or None for the synthetic demo.
        out: output folder (see the module doc), or None.
        scenario, resolution: the fitted scene's preset (``single``/``double``) and mouth mesh.
        names: the fitted parameters (default: glue strength, evaporation rate, onset, muscle gain;
            the demo: without the onset). start: start values by name (default: physical defaults,
            the onset aligned to the video's first opening); a parameter given here but not fitted
            is held at its value (with ``whole_clip``: refused, not supported yet).
        box, method, threshold, teeth, hull: the video analysis, as ``jaxlips extract``
            (``method`` None: ``lips``, or ``threshold`` when a number is given as ``threshold``).
        window: (start, duration) in s of the fitted part (duration None: to the end); default the
            first opening of a video, the whole synthetic clip.
        rise: the muscles' activation ramp (s; default :data:`~fitting.problem.OPENING_RISE` for the demo,
            for a video the presets' :data:`~jaxlips.lips.muscles.DEFAULT_RISE`, also the start of the
            fitted ``rise`` nuisance).
        dt_max: the largest time step (s, default the mesh's). max_steps, tolerance, search: the solver.
        nonsticky: also fit the non-sticky model with the same nuisances and report the L2 ratio.
        dtype: "float32" or "float64" (needs JAX's 64-bit mode). video: also write ``fitted.mp4``.
        progress: report on stderr. extra: more entries for ``result.extra`` (and ``params.json``).
        truth: the synthetic demo's true values (default :data:`fitting.synthetic.TRUE_PARAMETERS`).
        stderr_method: the standard errors' covariance method (:data:`fitting.covariance.METHODS`).
        systematic: add the measurement's systematic error to the error bars (:mod:`fitting.systematic`:
            renders of the fitted mouth measured as the video was); for a video or the demo, not for a
            curves CSV (no pixels to measure again), a whole clip or a glue profile.
        starts: LM runs from the start search's best distinct points (:func:`fit`).
        whole_clip: fit every opening and closure of the clip (or of ``window``) at once, with a
            muscle activation a(t) over it (:func:`fitting.clip.fit_whole_clip`); the demo then renders
            the ``speech`` preset (3 s, three openings) and fits it with the ``single`` glue.
        glue_profile: fit a glue profile along the mouth line with this many coefficients (0: none;
            :mod:`fitting.profile`), the count of openings in the residual; ``symmetric``: left and
            right tied. Reported as ``"glue_profile"`` in ``params.json``.
        event: the saliva's breaking law (:func:`~fitting.problem.fit_scene`): the hard switch with its
            break instants' derivatives (default for a video or a curves CSV: the law of the presets
            ``jaxlips simulate`` renders and the sharp breaks of real lips), or the smooth damage (default
            for the demo, rendered with it).

    Raises:
        FitError: bad input or a failed fit (one-line message). OutputError: ``out`` is not writable.
    """
    import jax.numpy as jnp

    from analysis import extract, read_csv
    from jaxlips.io.atomic import check_writable
    from jaxlips.lips.mesh import mouth_mesh

    from .problem import OPENING_RISE, VIDEO_NAMES, fit_scene, make_problem
    from .synthetic import synthetic_video
    from .target import Target
    from .window import (MOISTURE_LEFT, ORIGIN_MARGIN, aligned_onset, evaporation_start, onset_realignment,
                         opening_window, simulation_origin)

    if out is not None:
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise FitError(f"--out {out} exists and is not a folder")
        check_writable(out, folder=True)  # before the fit, not after
    rise = (OPENING_RISE if source is None else DEFAULT_RISE) if rise is None else float(rise)
    event = source is not None if event is None else bool(event)
    if dt_max is not None and not 0 < dt_max <= 5e-4:
        raise FitError(f"--dt-max must be in (0, 5e-4] s, got {dt_max}")
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise FitError(f"--tolerance must be a positive number, got {tolerance}")
    if stderr_method not in METHODS:
        raise FitError(f"--stderr must be one of {', '.join(METHODS)}, got {stderr_method!r}")
    if max_steps < 1:
        raise FitError(f"--max-steps must be at least 1, got {max_steps}")
    if starts < 1:
        raise FitError(f"--starts must be at least 1, got {starts}")
    if symmetric and not glue_profile:
        raise FitError("--symmetric shapes a glue profile: give --glue-profile N too")
    if glue_profile and whole_clip:
        raise FitError("--glue-profile with --whole-clip is not supported yet: fit a window (--from/--duration)")
    if glue_profile and not (2 if not symmetric else 1) <= glue_profile <= 16:
        raise FitError(f"--glue-profile takes 2 to 16 coefficients (1 to 16 with --symmetric), got {glue_profile}")
    start = dict(start or {})
    user_start = dict(start)  # what the caller gave (the demo adds its own starts below)
    jdtype = jnp.dtype(dtype)
    given_truth, truth = truth, None
    t0 = time.perf_counter()
    mesh = mouth_mesh(resolution)
    if source is None:
        _say(progress, "no input: the built-in demo (a synthetic mouth with known parameters)")
        demo = dict(scenario="speech", duration=3.0) if whole_clip else dict(scenario=scenario)
        sv = synthetic_video(**demo, resolution=mesh, dtype=jdtype, dt_max=dt_max, rise=rise, truth=given_truth,
                             event=event)
        target, fps, truth = sv.target, sv.fps, sv.truth

        def measure(values, phase, origin):  # the demo's render of other values, by a camera at another phase
            return synthetic_video(**demo, resolution=mesh, dtype=jdtype, dt_max=dt_max, rise=rise, event=event,
                                   truth=values,
                                   phase=phase, start=origin).target
        names = names or ("glue_strength", "evaporation_rate", "muscle_gain")
        for n, v in truth.items():
            start.setdefault(n, 2.0 * v)
        _say(progress, f"  rendered {len(target.t)} frames at {fps:g} fps, mouth box {sv.box}; true "
             + ", ".join(f"{k}={v:g}" for k, v in truth.items()))
    else:
        path = Path(source)
        if not path.exists():
            raise FitError(f"no such file: {path}")
        measure = None
        if path.suffix.lower() == ".csv":
            curves = read_csv(path)
        else:
            thr = threshold if threshold == "auto" else int(threshold)
            method = method or ("threshold" if thr != "auto" else "lips")
            _say(progress, f"extracting the mouth-opening curves of {path} (method {method}) ...")
            curves = extract(path, box=box, method=method, threshold=thr, teeth=teeth, hull=hull)
            mouth_px, how = int(curves.info["box"][2]), dict(method=method, threshold=thr, teeth=teeth, hull=hull)
        target = Target.from_curves(curves, source=str(path))
        fps = float(np.clip(round(1.0 / np.median(np.diff(target.t))), 10, 120))
        names = names or VIDEO_NAMES
        if window is None and not whole_clip:
            window = opening_window(target)
            _say(progress, f"window: the first opening, {window[0]:g} s for {window[1]:g} s "
                 "(give --from/--duration to choose another)")
    if window is not None:
        target = target.window(*window)
    if source is not None and measure is None and path.suffix.lower() != ".csv":
        def measure(values, phase, origin):  # our render of ``values`` at the video's mouth size, rate and window
            # on the video's frame grid (the simulation's origin, whole ms, is not on it): the render
            # starts at rest up to a frame earlier, so that its frames fall ``phase`` of a frame before
            # the video's, all of the window's frames (measured before: one frame lost and the phases
            # 0.02 frame off, on a preset video's window)
            grid = target.start - math.ceil((target.start - origin) * fps - 1e-6) / fps
            sv = synthetic_video(scenario=scenario, resolution=mesh, dtype=jdtype, dt_max=dt_max, rise=rise,
                                 event=event, truth=values, phase=phase, start=grid, fps=fps, mouth_px=mouth_px,
                                 duration=target.end - grid + 1.0 / fps, **how)
            return sv.target.window(target.start - (phase + 0.5) / fps, target.end - target.start + 1.0 / fps)
    if whole_clip:
        from .clip import WHOLE_CLIP_NAMES, fit_whole_clip

        other = [k for k in user_start if k not in WHOLE_CLIP_NAMES]
        if other:  # refused, not ignored: the whole-clip fit builds its own scenes
            raise FitError(f"--start {', '.join(other)}: --whole-clip fits {', '.join(WHOLE_CLIP_NAMES)} and cannot "
                           "hold other parameters yet")

        tol = dict(tolerance=tolerance)
        result, ns, problem = fit_whole_clip(
            target, mesh, fps=fps, scenario=scenario, start=start, dtype=jdtype, dt_max=dt_max, max_steps=max_steps,
            search=search, covariance_method=stderr_method, progress=progress, nonsticky=nonsticky, **tol)
        if progress:
            print(result.summary())
        info = {"window": list(window) if window is not None else None}
        nonsticky_curves = None if ns is None else ns.fitted
        if ns is not None:
            ratio = result.extra["l2_ratio_nonsticky_over_sticky"]
            _say(progress, "L2 ratio non-sticky / sticky, the same activation freedom (the paper found ~2.7 on "
                 "one opening): " + ", ".join(f"{m} {r:.2f}" if r is not None else f"{m} n/a" for m, r in ratio.items())
                 + f"; summed {result.extra['l2_sum_ratio_nonsticky_over_sticky']:.2f}")
        for i, o in enumerate(result.extra["openings"]):
            _say(progress, f"  opening {i + 1}: measured from {o['start_measured']:.3f} s, simulated from "
                 + (f"{o['start_simulated']:.3f} s" if o["start_simulated"] is not None else "(none)")
                 + f"; width {o['width_measured']:.3f} vs {o['width_simulated']:.3f} W"
                 + (f"; moisture {o['moisture_at_start']:.1f}" if o["moisture_at_start"] is not None else ""))
        return _finish(result, problem, mesh, fps, nonsticky_curves, info, truth, scenario, resolution, target,
                       extra, t0, out, video, progress)
    scene = fit_scene(scenario, mesh, fps=fps, dtype=jdtype, rise=rise, dt_max=dt_max, event=event)
    shape = {}
    if glue_profile:
        from .problem import COUNT_WEIGHT

        scene = scene.with_glue_profile(int(glue_profile), symmetric=symmetric)
        names = tuple(names) + ("glue_profile",) * ("glue_profile" not in names)
        if "glue_strength" not in names:
            raise FitError("--glue-profile needs glue_strength among the fitted parameters (the profile's mean)")
        shape = dict(count_weight=COUNT_WEIGHT)
    # start values of parameters that are not fitted hold them there (a typo is an error, not ignored)
    held = {k: v for k, v in user_start.items() if k not in names}
    if held:
        scalars = [k for k in PARAMETER_INFO if k not in ("activation", "glue_profile")]  # the array ones: not by --start
        unknown = [k for k in held if k not in scalars]
        if unknown:
            raise FitError(f"--start: unknown parameter(s) {', '.join(unknown)}: choose from {', '.join(scalars)}")
        bad = [k for k, v in held.items() if PARAMETER_INFO[k].positive and not v > 0]
        if bad:
            raise FitError(f"--start: {', '.join(bad)} must be positive")
        scene = scene.with_parameters(**{k: jnp.asarray(v, jdtype) for k, v in held.items()})
        _say(progress, "held at their --start values (not fitted): " + ", ".join(f"{k}={v:g}" for k, v in held.items()))
    problem = make_problem(scene, target, names, **shape)
    given_onset = "onset" in start
    start = {**start_values(problem), **start}
    dry = ()  # the default evaporation as a further LM start where the search starts moist
    if "evaporation_rate" in problem.names and source is not None and "evaporation_rate" not in user_start:
        m0 = float(scene.parameters(("initial_moisture",)).values()["initial_moisture"])
        phi = evaporation_start(target, m0, start["evaporation_rate"])
        if phi < start["evaporation_rate"]:
            dry = ({"evaporation_rate": start["evaporation_rate"]},)
            start["evaporation_rate"] = phi
            _say(progress, f"start evaporation rate {phi:.3g} /s: {MOISTURE_LEFT:.0%} of the moisture left at the "
                 f"video's first opening (M(t) = M0 - phi t on the clip's clock); LM also from {dry[0]['evaporation_rate']:g} /s")
    if "onset" in problem.names and source is not None and not given_onset:
        start["onset"] = aligned_onset(problem, start, target)
        _say(progress, f"start onset {start['onset']:.3f} s: the model's first opening on the video's")
    origin = simulation_origin(target, start.get("onset", float(scene.muscles.onset)),
                               ORIGIN_MARGIN if "onset" in problem.names else 0.0)
    if origin != 0:
        problem = make_problem(scene, target, names, origin=origin, **shape)
        _say(progress, f"the simulation starts at rest at {origin:.3f} s (clip time), with the moisture of that time")
    _say(progress, f"fitting {', '.join(problem.names)} on {len(target.t)} frames ({mesh.num_elements} elements, "
         f"{fps:g} fps)")
    tol = dict(rtol=tolerance, atol=tolerance)
    realign = None
    if "onset" in problem.names and source is not None and not given_onset:
        realign = onset_realignment(problem, target, origin)  # the search's grid points, each at its own onset
    also = []
    for d in dry if search else ():
        try:  # at its own onset, as the search's points are
            also.append(realign({**start, **d}) if realign is not None else {**start, **d})
        except FitError:
            also.append({**start, **d})
    result = fit(problem, start, max_steps=max_steps, search=search, progress=progress,
                 covariance_method=stderr_method, starts=starts, refine=REFINE_BLURS if event else (),
                 realign=realign, polish=event and search, also=also, **tol)
    if systematic and measure is not None and not glue_profile:
        from .systematic import PHASES, add_systematic

        _say(progress, f"error bars: the measurement's systematic error, from {len(PHASES)} renders of the fitted mouth "
             "measured as the video was (fitting.systematic)")
        result, why = add_systematic(result, problem, measure)
        if why:
            _say(progress, f"  {why}")
    if progress:
        print(result.summary())
    info: dict = {"window": list(window) if window is not None else None, "simulation_start": origin}
    if glue_profile:
        from .profile import profile_report

        info["glue_profile"] = profile_report(problem, result)
        g = info["glue_profile"]
        _say(progress, "glue profile (x: g): " + ", ".join(
            f"{x:+.1f}: {v:.3g}" for x, v in list(zip(g["x"], g["g"]))[:: max(1, len(g["x"]) // 8)]))
    nonsticky_curves = None
    if nonsticky:
        ns_scene = fit_scene("nonsticky", mesh, fps=fps, dtype=jdtype, rise=rise, dt_max=dt_max, event=event)
        nuisance = {k: v for k, v in held.items() if k in NONSTICKY_NUISANCES}
        if nuisance:  # the same held nuisances as the sticky fit
            ns_scene = ns_scene.with_parameters(**{k: jnp.asarray(v, jdtype) for k, v in nuisance.items()})
        ns_names = tuple(n for n in problem.names if n in NONSTICKY_NUISANCES) or ("muscle_gain",)
        _say(progress, "comparison: the best non-sticky fit (" + ", ".join(ns_names) + ")")
        ns_start = {n: result.values[n] for n in ns_names if n in result.values}
        ns_tol = max(tolerance, NONSTICKY_TOLERANCE)
        ns = fit(make_problem(ns_scene, target, ns_names, origin=origin), ns_start or None,
                 max_steps=min(max_steps, NONSTICKY_MAX_STEPS), progress=progress, search=False, rtol=ns_tol,
                 atol=ns_tol)
        nonsticky_curves = ns.fitted
        l2s, l2n = result.l2(), ns.l2()
        info["nonsticky"] = {"values": ns.values, "l2": l2n, "converged": ns.converged, "message": ns.message}
        ratio = {m: (l2n[m] / l2s[m] if l2s[m] > 0 else None) for m in l2s}
        info["l2_ratio_nonsticky_over_sticky"] = ratio
        _say(progress, ("non-sticky fit: converged" if ns.converged else f"non-sticky fit: NOT converged ({ns.message})")
             + f" after {ns.iterations} iterations")
        _say(progress, "L2 to the video, sticky vs non-sticky: " + ", ".join(
            f"{m} {l2s[m]:.3g} vs {l2n[m]:.3g}" for m in l2s))
        _say(progress, "L2 ratio non-sticky / sticky (above 1: the sticky model follows the video better; the paper "
             "found ~2.7): " + ", ".join(f"{m} {r:.2f}" if r is not None else f"{m} n/a" for m, r in ratio.items()))
    return _finish(result, problem, mesh, fps, nonsticky_curves, info, truth, scenario, resolution, target, extra, t0,
                   out, video, progress)


def _finish(result, problem, mesh, fps, nonsticky_curves, info, truth, scenario, resolution, target, extra, t0, out,
            video, progress):
    """The common end of :func:`fit_clip`: the truth's comparison, the result's extra, the files."""
    if truth is not None:
        info["truth"] = truth
        rel = {k: result.values[k] / v - 1 for k, v in truth.items() if k in result.values}
        info["relative_error"] = rel
        if progress:
            print("recovered vs true: " + ", ".join(
                f"{k} {result.values[k]:.4g} vs {truth[k]:.4g} ({100 * rel[k]:+.1f} %)" for k in rel))
    result.extra.update(info)
    result.extra["scenario"] = scenario
    result.extra["resolution"] = resolution
    result.extra["source"] = target.source
    result.extra["measurement_model"] = measurement_record(problem)
    result.extra.update(extra or {})
    result.extra["total_wall_time_s"] = time.perf_counter() - t0
    if not result.converged:
        _say(progress, f"warning: the fit did not converge ({result.message})")
    if out is not None:
        written = write_outputs(out, result, problem, mesh, fps, nonsticky_curves, video=video)
        _say(progress, f"wrote {out}/" + ", ".join(written))
    return result


def measurement_record(problem: FitProblem) -> dict | None:
    """What the fit assumed the analysis measures (``params.json``'s ``"measurement_model"``): the
    work width (px), the insets (area, width, height; work px), the slit gate (H₀, S; work px) and the
    soft metrics' visible gap and ramp (m), or None where the soft metrics were compared as they are."""
    if problem.work_width is None:
        return None
    listed = (lambda a: None if a is None else [float(v) for v in np.asarray(a)])  # noqa: E731
    return {"work_width_px": float(problem.work_width), "insets_px": listed(problem.insets),
            "slit_gate_px": listed(problem.gate), "visible_gap_m": float(problem.visible_gap),
            "visible_ramp_m": float(problem.tau)}


def write_outputs(out: Path, result, problem, mesh, fps: float, nonsticky_curves, *, video: bool = False) -> list[str]:
    """Write ``out``/params.json, curves.csv, fit.png (+ fitted.mp4) all or nothing: into a temporary
    folder beside ``out``, moved into ``out`` only when every file is complete (params.json last)."""
    from jaxlips.io.video import write_video
    from jaxlips.lips.simulate import simulate
    from jaxlips.render.painter import render_frames

    from .plots import plot_fit
    from .problem import fitted_scene, unknowns

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        names = list(OUTPUT_FILES)
        if video:
            traj = simulate(fitted_scene(problem, unknowns(problem, result.values)), n_frames=problem.n_frames)
            pos, dam, _ = traj.with_rest()
            write_video(tmp / "fitted.mp4", render_frames(mesh, pos, dam), fps)
            names.insert(0, "fitted.mp4")
        result.write_csv(tmp / "curves.csv", nonsticky=nonsticky_curves)
        plot_fit(result, tmp / "fit.png", nonsticky=nonsticky_curves, title=result.extra.get("source", ""))
        result.write_json(tmp / "params.json")
        out.mkdir(parents=True, exist_ok=True)
        for n in names:
            (tmp / n).replace(out / n)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return names
