"""The TLED model of an 8-node hexahedral mesh: materials, precomputed geometry, time step, constraints.

Total Lagrangian explicit dynamics as NiftySim's CPU solver (``shared/docs/TLED.md``): everything is
referred to the undeformed configuration, so the geometry is precomputed once
(:mod:`jaxlips.fem.hexahedra`) and a step costs one pass over the elements
(:mod:`jaxlips.fem.kernels`). The model is an immutable ``equinox.Module``; its array fields (μ, K,
ρ, damping, load magnitudes) can be replaced with ``eqx.tree_at`` and differentiated.

Internally displacements are stored component-first, ``(3, N)``; the public functions take and
return ``(N, 3)``.
"""

from __future__ import annotations

import math
import warnings
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxlips.errors import UnstableTimeStepError
from jaxlips.fem.hexahedra import hex_geometry, smallest_edge

__all__ = ["BoundaryConditions", "TLEDModel", "make_model", "critical_time_step", "check_dtype"]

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


def check_dtype(dtype) -> np.dtype:
    """``dtype`` as a NumPy float32 or float64 dtype; float64 needs JAX's 64-bit mode on."""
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
    dtype = check_dtype(dtype)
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
