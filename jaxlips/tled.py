"""Total Lagrangian explicit dynamics (TLED) for 8-node hexahedra, as NiftySim's CPU solver.

One-point integration at the element centre with Flanagan–Belytschko-style hourglass control acting
on the total displacement, neo-Hookean stress (:mod:`jaxlips.materials`), lumped masses and the
mass-damped central-difference update (``shared/docs/TLED.md``). Everything is referred to the
undeformed configuration, so the geometry is precomputed once (:mod:`jaxlips.hexahedra`) and a step
costs one pass over the elements.

The model (:class:`TLEDModel`) is an immutable ``equinox.Module``; :func:`simulate` is a pure,
jit-compiled function of it that scans over steps and keeps only the saved frames, so forward-mode
derivatives (``jax.jvp``) w.r.t. any array field (μ, K, ρ, damping, load magnitudes) cost a constant
multiple of a forward run with memory flat in the number of steps.

Internally displacements are stored component-first, ``(3, N)``; the public functions take and
return ``(N, 3)``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .errors import SimulationError, UnstableTimeStepError
from .hexahedra import hex_geometry, smallest_edge
from .loads import load_amplitude
from .materials import det3, neo_hookean_pk1

__all__ = [
    "BoundaryConditions",
    "TLEDModel",
    "Trajectory",
    "make_model",
    "lumped_mass",
    "internal_force",
    "critical_time_step",
    "simulate",
    "niftysim_num_updates",
    "deformation_gradient",
    "strain_energy",
]

Assembly = Literal["gather", "scatter"]


class BoundaryConditions(eqx.Module):
    """NiftySim constraints, dense over the nodes (component-first).

    Attributes:
        prescribed: (3, N) bool, DOFs set by ``Fix`` or ``Disp`` after every update.
        disp: (n_disp, 3, N) magnitudes of the ``Disp`` constraints (0 where not listed; a DOF listed
            twice holds the sum); the amplitude of constraint c is ``load_amplitude(disp_shapes[c], ·)``.
        force: (n_force, 3, N) nodal-force magnitudes (N) of the ``Force`` constraints.
        gravity: (n_grav, 3) accelerations g·direction (m/s²) of the ``Gravity`` constraints.
        gravity_mask: (n_grav, N) 1 on the nodes each gravity constraint acts on.
    """

    prescribed: Array
    disp: Array
    force: Array
    gravity: Array
    gravity_mask: Array
    disp_shapes: tuple[int, ...] = eqx.field(static=True)
    force_shapes: tuple[int, ...] = eqx.field(static=True)
    gravity_shapes: tuple[int, ...] = eqx.field(static=True)

    @staticmethod
    def free(num_nodes: int) -> "BoundaryConditions":
        """No constraint at all."""
        return BoundaryConditions(
            prescribed=np.zeros((3, num_nodes), bool),
            disp=np.zeros((0, 3, num_nodes)),
            force=np.zeros((0, 3, num_nodes)),
            gravity=np.zeros((0, 3)),
            gravity_mask=np.zeros((0, num_nodes)),
            disp_shapes=(),
            force_shapes=(),
            gravity_shapes=(),
        )


class TLEDModel(eqx.Module):
    """A hexahedral mesh with its materials, precomputed geometry, time step and constraints.

    Build it with :func:`make_model`. Array fields may be replaced (``eqx.tree_at``) to change
    parameters; derivatives flow through ``mu``, ``bulk``, ``density``, ``damping``, ``hg_kappa``
    and the constraint magnitudes.

    Attributes (E elements, N nodes):
        nodes: (N, 3) reference coordinates (m).
        conn: (8, E) node indices per element corner.
        grad: (8, 3, E) centre gradients ∂N_a/∂X_k.
        volume: (E,) reference volumes (m³).
        gamma: (8, 4, E) hourglass shape vectors.
        hg_geom: (E,) V a / 8, the geometric hourglass factor.
        mu, bulk, density: (E,) material per element (Pa, Pa, kg/m³).
        hg_kappa: hourglass coefficient κ (NiftySim ``HGKappa``).
        damping: mass-proportional damping α (1/s).
        incidence: (N, M) flat indices a·E + e of the element corners at each node, padded with 8E.
        dt: time step (s). total_time: the load curves' period T (s).
        assembly: ``"gather"`` (over ``incidence``) or ``"scatter"`` (``.at[].add``).
    """

    nodes: Array
    conn: Array
    grad: Array
    volume: Array
    gamma: Array
    hg_geom: Array
    mu: Array
    bulk: Array
    density: Array
    hg_kappa: Array
    damping: Array
    incidence: Array
    bcs: BoundaryConditions
    dt: float = eqx.field(static=True)
    total_time: float = eqx.field(static=True)
    assembly: str = eqx.field(static=True, default="scatter")

    @property
    def num_nodes(self) -> int:
        return self.nodes.shape[0]

    @property
    def num_elements(self) -> int:
        return self.conn.shape[1]

    @property
    def dtype(self):
        return self.grad.dtype


class Trajectory(eqx.Module):
    """Result of :func:`simulate`.

    Attributes:
        u: (F, N, 3) displacements at the saved frames (m).
        steps: (F,) number of updates completed at each saved frame.
        time: (F,) time of each saved frame (s), ``steps · dt``.
        u_final: (N, 3) displacement after the last update.
        first_nonfinite_step: index of the first update that produced NaN/inf, or −1.
    """

    u: Array
    steps: Array
    time: Array
    u_final: Array
    first_nonfinite_step: Array


def _incidence_table(conn_t: np.ndarray, num_nodes: int) -> np.ndarray:
    """(N, M) flat corner indices a·E + e incident on each node, padded with 8E."""
    n_el = conn_t.shape[1]
    flat_nodes = conn_t.reshape(-1)  # index a*E + e
    order = np.argsort(flat_nodes, kind="stable")
    counts = np.bincount(flat_nodes, minlength=num_nodes)
    width = max(int(counts.max()) if counts.size else 0, 1)
    table = np.full((num_nodes, width), 8 * n_el, dtype=np.int32)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(flat_nodes.size) - np.repeat(starts, counts)
    table[flat_nodes[order], rank] = order
    return table


def _per_element(value, n_el: int, name: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (n_el,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        bad = int(np.argmax(~np.isfinite(arr) | (arr <= 0)))
        raise ValueError(f"{name} must be positive and finite: element {bad} has {name} = {arr[bad]}")
    return arr


def _check_dtype(dtype) -> np.dtype:
    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.float64):
        raise ValueError(f"dtype must be float32 or float64, got {dtype}")
    if dtype == np.float64 and not jax.config.read("jax_enable_x64"):
        raise ValueError(
            "float64 needs 64-bit JAX: call jax.config.update('jax_enable_x64', True) first "
            "(or set JAX_ENABLE_X64=1)"
        )
    return dtype


def critical_time_step(
    nodes: ArrayLike, conn: ArrayLike, mu: ArrayLike, bulk: ArrayLike, density: ArrayLike
) -> tuple[float, int]:
    """Estimated critical time step min_e L_e / c_e and the element that sets it.

    L_e is the shortest edge of element e and c_e = √((K + 4μ/3)/ρ) its dilatational wave speed.
    """
    nodes, conn = np.asarray(nodes, np.float64), np.asarray(conn)
    n_el = conn.shape[0]
    c = np.sqrt((np.broadcast_to(bulk, n_el) + 4.0 * np.broadcast_to(mu, n_el) / 3.0) / np.broadcast_to(density, n_el))
    dt_e = smallest_edge(nodes, conn) / c
    e = int(np.argmin(dt_e))
    return float(dt_e[e]), e


def make_model(
    nodes: ArrayLike,
    conn: ArrayLike,
    *,
    mu: ArrayLike,
    bulk: ArrayLike,
    density: ArrayLike,
    dt: float,
    total_time: float | None = None,
    damping: float = 0.0,
    hg_kappa: float = 0.075,
    bcs: BoundaryConditions | None = None,
    dtype=jnp.float32,
    assembly: Assembly = "scatter",
    check_time_step: Literal["error", "warn", "off"] = "error",
) -> TLEDModel:
    """Precompute a TLED model.

    Args:
        nodes: (N, 3) reference coordinates (m).
        conn: (E, 8) node indices per element, VTK_HEXAHEDRON order.
        mu, bulk, density: per element (E,) or scalars: shear and bulk moduli (Pa), density (kg/m³).
        dt: time step (s). total_time: period T of the load curves (s); defaults to ``dt``.
        damping: mass-proportional damping coefficient α (1/s). hg_kappa: hourglass coefficient κ.
        bcs: constraints (default: none). dtype: float32 (speed) or float64 (tests, references).
        assembly: how element forces are summed into nodes (see :class:`TLEDModel`): ``"scatter"``
            (``.at[].add``, the default: 10–15 % faster per step than the gather on this 2-core CPU,
            measured on the 25,600-element timing model) or ``"gather"`` over the node-incidence table.
        check_time_step: what to do when ``dt`` exceeds the critical time step estimate.

    Raises:
        MeshError: inverted or degenerate element (named). UnstableTimeStepError: ``dt`` too large.
    """
    dtype = _check_dtype(dtype)
    nodes_np = np.asarray(nodes, dtype=np.float64)
    conn_np = np.asarray(conn, dtype=np.int64)
    geom = hex_geometry(nodes_np, conn_np)
    n_el, n_nodes = conn_np.shape[0], nodes_np.shape[0]
    mu_np = _per_element(mu, n_el, "mu")
    bulk_np = _per_element(bulk, n_el, "bulk")
    rho_np = _per_element(density, n_el, "density")
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"time step must be positive, got {dt}")
    if assembly not in ("gather", "scatter"):
        raise ValueError(f"assembly must be 'gather' or 'scatter', got {assembly!r}")
    if check_time_step != "off":
        dt_crit, e = critical_time_step(nodes_np, conn_np, mu_np, bulk_np, rho_np)
        if dt > dt_crit:
            msg = (
                f"time step {dt:.3g} s exceeds the critical time step {dt_crit:.3g} s "
                f"(element {e}: shortest edge {smallest_edge(nodes_np, conn_np[e:e+1])[0]:.3g} m, "
                f"wave speed {math.sqrt((bulk_np[e] + 4 * mu_np[e] / 3) / rho_np[e]):.3g} m/s); "
                f"use dt <= {dt_crit:.3g} s or a coarser/stiffer-free mesh"
            )
            if check_time_step == "error":
                raise UnstableTimeStepError(msg)
            warnings.warn(msg, stacklevel=2)
    conn_t = np.ascontiguousarray(conn_np.T).astype(np.int32)
    if bcs is None:
        bcs = BoundaryConditions.free(n_nodes)
    f = lambda a: jnp.asarray(a, dtype=dtype)  # noqa: E731
    bcs = eqx.tree_at(
        lambda b: (b.disp, b.force, b.gravity, b.gravity_mask),
        bcs,
        (f(bcs.disp), f(bcs.force), f(bcs.gravity), f(bcs.gravity_mask)),
    )
    bcs = eqx.tree_at(lambda b: b.prescribed, bcs, jnp.asarray(bcs.prescribed, dtype=bool))
    return TLEDModel(
        nodes=f(nodes_np),
        conn=jnp.asarray(conn_t),
        grad=f(geom.grad),
        volume=f(geom.volume),
        gamma=f(geom.gamma),
        hg_geom=f(geom.hg_geom),
        mu=f(mu_np),
        bulk=f(bulk_np),
        density=f(rho_np),
        hg_kappa=f(hg_kappa),
        damping=f(damping),
        incidence=jnp.asarray(_incidence_table(conn_t, n_nodes)),
        bcs=bcs,
        dt=float(dt),
        total_time=float(total_time if total_time is not None else dt),
        assembly=assembly,
    )


# ----------------------------------------------------------------------------------------------
# Kernels (component-first layout, element axis last)


class _Kernel(eqx.Module):
    """The model's per-element arrays split into separate (E,) vectors.

    Built once per jitted call, outside the time loop, so the step reads independent contiguous
    buffers: measured 1.8× faster on this CPU than slicing the stacked (8, 3, E) arrays in the step.
    """

    conn: tuple  # 8 × (E,) node ids
    conn_flat: Array  # (8E,) node id of corner a·E + e
    grad: tuple  # 8 × 3 × (E,)
    gamma: tuple  # 8 × 4 × (E,)
    p_scale: Array  # (E,) volume
    k_hg: Array  # (E,) hourglass stiffness κ V a/8 (K + 4μ/3)
    mu: Array
    bulk: Array
    incidence: Array  # (N, M)
    assembly: str = eqx.field(static=True)
    num_nodes: int = eqx.field(static=True)

    @staticmethod
    def of(model: "TLEDModel") -> "_Kernel":
        return _Kernel(
            conn=tuple(model.conn[a] for a in range(8)),
            conn_flat=model.conn.reshape(-1),
            grad=tuple(tuple(model.grad[a, j] for j in range(3)) for a in range(8)),
            gamma=tuple(tuple(model.gamma[a, m] for m in range(4)) for a in range(8)),
            p_scale=model.volume,
            k_hg=model.hg_kappa * model.hg_geom * (model.bulk + (4.0 / 3.0) * model.mu),
            mu=model.mu,
            bulk=model.bulk,
            incidence=model.incidence,
            assembly=model.assembly,
            num_nodes=model.num_nodes,
        )


# The kernels below are written as explicit sums of (E,)-vectors rather than broadcast-and-reduce
# expressions: XLA fuses them into a few vectorised loops over elements (several times faster on
# CPU), and jax 0.10's YNNPACK reduce fusion miscompiles float32 multiply-then-reduce over a middle
# axis for large E (results off by O(1); see ``jaxlips/__init__.py`` and
# tests/test_tled.py::test_float32_matches_float64_on_large_mesh).


def _corners(k: _Kernel, u_t: Array) -> list[list[Array]]:
    """u_e[i][a]: component i of the displacement of corner a of every element, (E,) each."""
    return [[u_t[i][k.conn[a]] for a in range(8)] for i in range(3)]


def _corner_sum(values: list[Array], weights: tuple, col: int) -> Array:
    """Σ_a values[a] · weights[a][col] over the 8 corners, (E,): written out, no reduction."""
    acc = values[0] * weights[0][col]
    for a in range(1, 8):
        acc = acc + values[a] * weights[a][col]
    return acc


def _deformation_gradient(k: _Kernel, u_e) -> Array:
    rows = []
    for i in range(3):
        row = [_corner_sum(u_e[i], k.grad, j) for j in range(3)]
        row[i] = row[i] + 1.0
        rows.append(jnp.stack(row))
    return jnp.stack(rows)


def _element_forces(k: _Kernel, u_e, f_def: Array, scale: Array | None) -> list[list[Array]]:
    """f[i][a]: component i of the nodal force V · P ∂N_a/∂X + k γ γᵀ u on corner a, (E,) each,
    times ``scale``. Kept as lists of vectors (not stacked): stacking to (8, E) and flattening made
    the whole step 2.6× slower on the coarse mouth (measured: 118 vs 45 µs per force evaluation)."""
    p = neo_hookean_pk1(f_def, k.mu, k.bulk) * k.p_scale
    k_hg = k.k_hg
    if scale is not None:
        p, k_hg = p * scale, k_hg * scale
    out = []
    for i in range(3):
        modes = [_corner_sum(u_e[i], k.gamma, m) * k_hg for m in range(4)]
        row = []
        for a in range(8):
            f = p[i, 0] * k.grad[a][0] + p[i, 1] * k.grad[a][1] + p[i, 2] * k.grad[a][2]
            for m in range(4):
                f = f + k.gamma[a][m] * modes[m]
            row.append(f)
        out.append(row)
    return out


def _assemble_component(k: _Kernel, values: list[Array]) -> Array:
    """8 × (E,) corner values -> (N,) nodal sums."""
    dtype = values[0].dtype
    if k.assembly == "scatter":
        return jnp.zeros(k.num_nodes, dtype).at[k.conn_flat].add(jnp.concatenate(values))
    padded = jnp.concatenate(list(values) + [jnp.zeros(1, dtype)])
    return padded[k.incidence].sum(axis=-1)


def _internal_force_k(k: _Kernel, u_t: Array, element_scale: Array | None = None) -> tuple[Array, Array]:
    """Internal force (3, N) and the deformation gradients (3, 3, E) at displacement u_t (3, N)."""
    u_e = _corners(k, u_t)
    f_def = _deformation_gradient(k, u_e)
    fe = _element_forces(k, u_e, f_def, element_scale)
    return jnp.stack([_assemble_component(k, c) for c in fe]), f_def


def _internal_force_t(model: TLEDModel, u_t: Array, element_scale: Array | None = None) -> Array:
    return _internal_force_k(_Kernel.of(model), u_t, element_scale)[0]


def deformation_gradient(model: TLEDModel, u: Float[ArrayLike, "N 3"]) -> Float[Array, "E 3 3"]:
    """F = I + Σ_a u_a ⊗ ∂N_a/∂X at each element centre, for displacement ``u`` (N, 3)."""
    k = _Kernel.of(model)
    u_t = jnp.asarray(u, model.dtype).T
    return jnp.moveaxis(_deformation_gradient(k, _corners(k, u_t)), -1, 0)


@eqx.filter_jit
def internal_force(
    model: TLEDModel, u: Float[ArrayLike, "N 3"], element_scale: Float[ArrayLike, "E"] | None = None
) -> Float[Array, "N 3"]:
    """Global internal nodal force (N) at displacement ``u`` (m), reactions included.

    ``element_scale`` (E,) multiplies each element's elastic and hourglass forces (e.g. 1 − damage).
    """
    u_t = jnp.asarray(u, model.dtype).T
    scale = None if element_scale is None else jnp.asarray(element_scale, model.dtype)
    return _internal_force_t(model, u_t, scale).T


@eqx.filter_jit
def strain_energy(model: TLEDModel, u: Float[ArrayLike, "N 3"]) -> Float[Array, ""]:
    """Stored energy (J): Σ_e V_e Ψ(F_e) plus the hourglass energy ½ uᵀ H u."""
    k = _Kernel.of(model)
    u_t = jnp.asarray(u, model.dtype).T
    u_e = _corners(k, u_t)
    f_def = _deformation_gradient(k, u_e)
    j = det3(f_def)
    tr_c = jnp.sum(f_def * f_def, axis=(0, 1))
    psi = 0.5 * k.mu * (j ** (-2.0 / 3.0) * tr_c - 3.0) + 0.5 * k.bulk * (j - 1.0) ** 2
    hg = 0.0
    for i in range(3):
        for m in range(4):
            mode = _corner_sum(u_e[i], k.gamma, m)
            hg = hg + mode * mode
    return jnp.sum(k.p_scale * psi + 0.5 * k.k_hg * hg)


@eqx.filter_jit
def lumped_mass(model: TLEDModel) -> Float[Array, "N"]:
    """Lumped nodal masses (kg): each element gives ρV/8 to each of its corners."""
    per_corner = model.density * model.volume / 8.0
    return _assemble_component(_Kernel.of(model), [per_corner] * 8)


def niftysim_num_updates(total_time: float, dt: float) -> int:
    """NiftySim's number of updates: N + 1 with N = int(T/Δt + 0.5)."""
    return int(total_time / dt + 0.5) + 1


def _central_difference_coefficients(mass: Array, damping: Array, dt: float):
    """A, B, C of u⁺ = A (R − F) + B u + C u⁻ for mass-proportional damping."""
    a = 1.0 / (mass / dt**2 + damping * mass / (2.0 * dt))
    b = 2.0 * mass * a / dt**2
    c = damping * mass * a / (2.0 * dt) - b / 2.0
    return a, b, c


def _external_force_t(model: TLEDModel, mass: Array, time: Array) -> Array:
    bcs = model.bcs
    rel = time / model.total_time
    r = jnp.zeros((3, model.num_nodes), model.dtype)
    for c, shape in enumerate(bcs.force_shapes):
        r = r + load_amplitude(shape, rel) * bcs.force[c]
    for c, shape in enumerate(bcs.gravity_shapes):
        r = r + load_amplitude(shape, rel) * bcs.gravity[c][:, None] * (bcs.gravity_mask[c] * mass)[None]
    return r


def _prescribed_t(model: TLEDModel, time: Array) -> Array:
    bcs = model.bcs
    rel = time / model.total_time
    d = jnp.zeros((3, model.num_nodes), model.dtype)
    for c, shape in enumerate(bcs.disp_shapes):
        d = d + load_amplitude(shape, rel) * bcs.disp[c]
    return d


@eqx.filter_jit
def _simulate(model: TLEDModel, n_steps: int, save_every: int, u0: Array | None):
    dt = model.dt
    mass = lumped_mass(model)
    a, b, c = _central_difference_coefficients(mass, model.damping, dt)
    kernel = _Kernel.of(model)
    prescribed = model.bcs.prescribed
    zero = jnp.zeros((3, model.num_nodes), model.dtype)

    def step(carry, n):
        u, u_prev, bad = carry
        # R^n uses the amplitude at nΔt, except R⁰ = 0 (NiftySim's one-step lag).
        r = jnp.where(n > 0, _external_force_t(model, mass, n * dt), zero)
        u_next = a * (r - _internal_force_k(kernel, u)[0]) + b * u + c * u_prev
        u_next = jnp.where(prescribed, _prescribed_t(model, (n + 1) * dt), u_next)
        bad = jnp.where((bad < 0) & ~jnp.all(jnp.isfinite(u_next)), n.astype(jnp.int32), bad)
        return (u_next, u, bad), None

    def frame(carry, start):
        carry, _ = jax.lax.scan(step, carry, start + jnp.arange(save_every, dtype=jnp.int32))
        return carry, carry[0].T

    n_frames, rest = divmod(n_steps, save_every)
    start = zero if u0 is None else jnp.asarray(u0, model.dtype).T
    carry = (start, start, jnp.asarray(-1, jnp.int32))
    starts = jnp.arange(n_frames, dtype=jnp.int32) * save_every
    carry, saved = jax.lax.scan(frame, carry, starts)
    if rest:
        carry, _ = jax.lax.scan(step, carry, n_frames * save_every + jnp.arange(rest, dtype=jnp.int32))
    steps = (jnp.arange(n_frames, dtype=jnp.int32) + 1) * save_every
    return Trajectory(
        u=saved,
        steps=steps,
        time=steps.astype(model.dtype) * dt,
        u_final=carry[0].T,
        first_nonfinite_step=carry[2],
    )


def simulate(
    model: TLEDModel,
    n_steps: int | None = None,
    *,
    save_every: int | None = None,
    u0: Float[ArrayLike, "N 3"] | None = None,
    check_finite: bool = True,
) -> Trajectory:
    """Run the explicit dynamics from rest (jit-compiled; recompiles per ``n_steps``/``save_every``).

    Args:
        model: the model.
        n_steps: number of updates; default NiftySim's ``int(T/Δt + 0.5) + 1``.
        save_every: keep the displacement every this many updates (default: only the final state is
            kept, as one frame). Memory is proportional to the number of saved frames only.
        u0: initial displacement (N, 3), at rest (default: zero).
        check_finite: raise :class:`SimulationError` if any update produced NaN/inf (skipped
            automatically under a JAX transformation, where the index is still returned).

    Returns:
        A :class:`Trajectory`.
    """
    if n_steps is None:
        n_steps = niftysim_num_updates(model.total_time, model.dt)
    n_steps = int(n_steps)
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    save_every = n_steps if save_every is None else int(save_every)
    if not 1 <= save_every <= n_steps:
        raise ValueError(f"save_every must be in [1, n_steps={n_steps}], got {save_every}")
    if u0 is not None and jnp.shape(u0) != (model.num_nodes, 3):
        raise ValueError(f"u0 must have shape ({model.num_nodes}, 3), got {jnp.shape(u0)}")
    traj = _simulate(model, n_steps, save_every, u0)
    if check_finite:
        try:
            bad = int(traj.first_nonfinite_step)
        except jax.errors.ConcretizationTypeError:  # under jvp/vmap/jit: the caller checks
            bad = -1
        if bad >= 0:
            raise SimulationError(
                f"the simulation produced NaN/inf at update {bad} (t = {(bad + 1) * model.dt:.6g} s): "
                "the time step is too large for this mesh/material, or the loads invert an element"
            )
    return traj
