"""The lip scene's time step: the frame-dividing rule, the default steps, the stable-step estimates.

Formulations (:data:`FORMULATIONS`): ``"scaled"`` (default) gives the slit row's node pairs added
inertia on their relative motion only (:mod:`jaxlips.lips.slit_inertia`: the thin saliva layer and
the thin tissue beyond the corners no longer set the step); ``"reference"`` is the saliva as plain
solid elements with lumped masses at the paper's Δt = 1e-5 s. Stable steps by power iteration
(:func:`stable_time_step`, intact layer; reference → scaled): coarse 7.7e-5 → 2.8e-4 s, medium
5.0e-5 → 1.8e-4 s, paper 3.9e-5 → 1.4e-4 s (see :mod:`jaxlips.lips.scene` for what limits them).

Time step rule: the frame period 1/fps must be a whole number of steps, so
``steps_per_frame = ceil((1/fps) / dt_max)`` and ``dt = (1/fps) / steps_per_frame`` — the largest
step ≤ ``dt_max`` dividing the frame period. At 60 fps on the coarse mesh: 82 steps per frame,
Δt = 2.033e-4 s; reference: 1667 steps per frame, Δt = 9.998e-6 s.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxlips.fem.kernels import ElementKernel, kernel_force, lumped_mass
from jaxlips.fem.model import critical_time_step
from jaxlips.lips.constants import SALIVA_MATERIAL, TISSUE_MATERIAL
from jaxlips.lips.mesh import SALIVA, LipMesh, mouth_mesh
from jaxlips.lips.slit_inertia import apply_mass, solve_mass

__all__ = [
    "DEFAULT_DT", "STABLE_STEP_SHARE", "REFERENCE_DT", "FORMULATIONS", "STABLE_DT", "frame_time_step",
    "materials", "tissue_time_step", "named_resolution", "stable_step_estimate", "default_time_step",
    "stable_time_step",
]

#: Default time step (s) of the ``"scaled"`` formulation per named mouth mesh: ~0.7 of the stable
#: step the power iteration finds there (:func:`stable_time_step`, intact layer: coarse 2.79e-4,
#: medium 1.81e-4, paper 1.36e-4 s), which is set by the saliva's hourglass control of its in-plane
#: mode, with the tissue next (see the module doc). Other meshes: :func:`default_time_step`.
DEFAULT_DT = {"coarse": 2.05e-4, "medium": 1.25e-4, "paper": 1.02e-4}
#: The default step of a mesh that is not one of the named ones, as a share of its stable step.
STABLE_STEP_SHARE = 0.7
#: Time step (s) of the reference formulation (the saliva as plain solid elements; the paper's Δt).
REFERENCE_DT = 1e-5
#: ``"scaled"``: selective mass scaling of the slit row at the tissue's step (default);
#: ``"reference"``: today's solid saliva elements with lumped masses at Δt = 1e-5 s.
FORMULATIONS = ("scaled", "reference")
def frame_time_step(fps: float, dt_max: float = REFERENCE_DT) -> tuple[float, int]:
    """(dt, steps_per_frame): the largest step ≤ dt_max that divides the frame period 1/fps."""
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be positive, got {fps}")
    if not (dt_max > 0 and math.isfinite(dt_max)):
        raise ValueError(f"dt_max must be positive, got {dt_max}")
    period = 1.0 / fps
    n = max(1, math.ceil(period / dt_max * (1 - 1e-12)))
    return period / n, n


def materials(mesh: LipMesh):
    """(μ, K, ρ) per element of ``mesh`` (E,) each: saliva or tissue (:mod:`jaxlips.lips.constants`)."""
    sal = np.asarray(mesh.region) == SALIVA
    t, s = TISSUE_MATERIAL, SALIVA_MATERIAL
    return (np.where(sal, s.mu, t.mu), np.where(sal, s.bulk, t.bulk), np.where(sal, s.density, t.density))


def tissue_time_step(mesh: LipMesh) -> tuple[float, int]:
    """Element estimate min L/c (s) over the elements outside the slit row, and the element."""
    mu, bulk, rho = materials(mesh)
    _, slit, _ = mesh.slit_pairs()
    others = np.setdiff1d(np.arange(mesh.num_elements), slit)
    dt, e = critical_time_step(mesh.nodes, mesh.elements[others], mu[others], bulk[others], rho[others])
    return dt, int(others[e])


@functools.lru_cache(maxsize=1)
def _named_meshes() -> dict[str, LipMesh]:
    return {name: mouth_mesh(name) for name in DEFAULT_DT}


def named_resolution(mesh: LipMesh) -> str | None:
    """The name of ``mesh`` if it is one of :func:`~jaxlips.lips.mesh.mouth_mesh`'s named meshes with
    the default geometry (equal geometry: :meth:`~jaxlips.lips.mesh.LipMesh.fingerprint`), else None."""
    return next((name for name, ref in _named_meshes().items() if ref == mesh), None)


#: Stable steps (s) of the named meshes' intact scenes by :func:`stable_time_step` (float64, 400
#: iterations), per formulation at its default step; tests/lips/test_timestep.py checks them.
STABLE_DT = {
    "scaled": {"coarse": 2.79e-4, "medium": 1.81e-4, "paper": 1.36e-4},
    "reference": {"coarse": 7.72e-5, "medium": 5.04e-5, "paper": 3.85e-5},
}


def stable_step_estimate(scene, mesh: LipMesh) -> float:
    """The stable step (s) of ``scene`` built on ``mesh``: :data:`STABLE_DT` for the named meshes,
    else :func:`stable_time_step` (a power iteration, a few seconds)."""
    name = named_resolution(mesh)
    if name is not None:
        return STABLE_DT[scene.formulation][name]
    return stable_time_step(scene)


def default_time_step(mesh: LipMesh, formulation: str = "scaled") -> float:
    """The default ``dt_max`` (s): :data:`REFERENCE_DT` for ``"reference"``; for ``"scaled"``
    :data:`DEFAULT_DT` on the named mouth meshes, else :data:`STABLE_STEP_SHARE` × the power-iteration
    stable step of the mesh's scene (a few seconds to compute), at most the tissue's element estimate."""
    if formulation == "reference":
        return REFERENCE_DT
    name = named_resolution(mesh)
    if name is not None:
        return DEFAULT_DT[name]
    from jaxlips.lips.scene import make_scene  # the scene is built from this module's default step

    tissue_dt = tissue_time_step(mesh)[0]
    probe = make_scene(mesh, dt_max=0.5 * tissue_dt, dtype=jnp.float32)
    return min(tissue_dt, STABLE_STEP_SHARE * stable_time_step(probe))


@eqx.filter_jit
def _power_iteration(scene, damage: Array, iterations: int) -> Array:
    model = scene.model
    kernel = ElementKernel.of(model)
    mass = lumped_mass(model)
    free = ~model.bcs.prescribed
    n_tissue = model.num_elements - scene.saliva_elements.shape[0]
    scale = jnp.concatenate([jnp.ones(n_tissue, model.dtype), 1.0 - damage])
    beta = None if scene.inertia is None else scene.inertia.beta(damage)
    zero = jnp.zeros((3, model.num_nodes), model.dtype)

    def stiffness(v):
        return jax.jvp(lambda u: kernel_force(kernel, u, scale)[0], (zero,), (v,))[1]

    def body(v, _):
        w = jnp.where(free, solve_mass(scene.inertia, beta, mass, stiffness(v)), 0.0)
        return w / jnp.sqrt(jnp.sum(w * w)), None

    v0 = jnp.where(free, jnp.sin(jnp.arange(3 * model.num_nodes, dtype=model.dtype).reshape(3, -1) * 1.2345), 0.0)
    v, _ = jax.lax.scan(body, v0 / jnp.sqrt(jnp.sum(v0 * v0)), None, length=iterations)
    lam = jnp.sum(v * stiffness(v)) / jnp.sum(v * apply_mass(scene.inertia, beta, mass, v))
    return 2.0 / jnp.sqrt(lam)


def stable_time_step(scene, *, iterations: int = 400, damage: ArrayLike | None = None) -> float:
    """Stable step 2/ω_max (s) of the scene's undamped central differences at rest: ω_max² the largest
    eigenvalue of M⁻¹K, K the stiffness at rest with the saliva scaled by (1 − ``damage``) (default:
    the scene's initial damage) and M the scene's mass matrix (lumped, plus the slit row's pair
    blocks for ``"scaled"``), by power iteration. Mass damping only widens the stable range.

    A linearised estimate: large deformations stiffen the tissue in compression, so keep Δt below it
    (the default step is ≤ 0.7 of it on every mouth mesh, see the module doc).
    """
    d = scene.initial_damage if damage is None else jnp.asarray(damage, scene.dtype)
    return float(_power_iteration(scene, d, int(iterations)))
