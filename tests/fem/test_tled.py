"""Physics, gradients and error handling of the TLED solver (float64 unless stated)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlips import (
    BoundaryConditions,
    LoadShape,
    MeshError,
    SimulationError,
    UnstableTimeStepError,
    internal_force,
    lumped_mass,
    make_model,
    simulate_model,
    strain_energy,
)
from jaxlips.fem.hexahedra import XI
from jaxlips.fem.integrator import central_difference, central_difference_coefficients, rollout
from jaxlips.fem.kernels import deformation_gradient
from jaxlips.fem.loads import load_amplitude
from jaxlips.fem.materials import neo_hookean_pk1, neo_hookean_pk2


def block(nx, ny, nz, h=0.01, jitter=0.0, seed=0):
    """A structured block of hexahedra (VTK order), optionally with jittered interior nodes."""
    g = np.stack(np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), np.arange(nz + 1), indexing="ij"), -1)
    nodes = g.reshape(-1, 3).astype(float) * h
    if jitter:
        nodes += np.random.default_rng(seed).uniform(-jitter, jitter, nodes.shape) * h
    idx = lambda i, j, k: (i * (ny + 1) + j) * (nz + 1) + k  # noqa: E731
    conn = [
        [idx(i, j, k), idx(i + 1, j, k), idx(i + 1, j + 1, k), idx(i, j + 1, k),
         idx(i, j, k + 1), idx(i + 1, j, k + 1), idx(i + 1, j + 1, k + 1), idx(i, j + 1, k + 1)]
        for i in range(nx) for j in range(ny) for k in range(nz)
    ]
    return nodes, np.array(conn)


def test_hourglass_vanishes_for_rigid_and_affine_motion():
    nodes, conn = block(2, 2, 2, jitter=0.15)
    rng = np.random.default_rng(1)
    stiff = make_model(nodes, conn, mu=1e3, bulk=5e4, density=1e3, dt=1e-4, hg_kappa=5.0, dtype=np.float64)
    none = eqx.tree_at(lambda m: m.hg_kappa, stiff, jnp.asarray(0.0))
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    affine = rng.normal(scale=0.05, size=(3, 3))
    for u in (nodes @ rot.T - nodes + 0.01, nodes @ affine.T + rng.normal(size=3) * 1e-3):
        diff = np.asarray(internal_force(stiff, u) - internal_force(none, u))
        assert np.abs(diff).max() < 1e-12 * max(1.0, np.abs(np.asarray(internal_force(stiff, u))).max())
    # ...but a genuine hourglass mode is resisted
    u_hg = np.zeros_like(nodes)
    u_hg[:, 0] = 1e-3 * np.sign(np.sin(37.0 * nodes.sum(1)))
    assert np.abs(np.asarray(internal_force(stiff, u_hg) - internal_force(none, u_hg))).max() > 1e-6


def test_rigid_motion_gives_no_force():
    nodes, conn = block(2, 2, 1, jitter=0.1)
    model = make_model(nodes, conn, mu=800.0, bulk=7000.0, density=1050.0, dt=1e-4, dtype=np.float64)
    rot = np.linalg.qr(np.random.default_rng(2).normal(size=(3, 3)))[0]
    if np.linalg.det(rot) < 0:
        rot[:, 0] *= -1
    f = np.asarray(internal_force(model, nodes @ rot.T - nodes + 0.02))
    assert np.abs(f).max() < 1e-9


def test_single_element_patch_against_hand_derived_stress():
    """Unit cube, homogeneous stretch F = diag(λ1, λ2, λ3): the hand-derived neo-Hookean S."""
    h, mu, bulk = 0.1, 1052.0, 52249.0
    nodes, conn = (XI + 1) / 2 * h, np.arange(8)[None]
    model = make_model(nodes, conn, mu=mu, bulk=bulk, density=1e3, dt=1e-3, dtype=np.float64)
    lam = np.array([1.3, 0.9, 1.05])
    u = nodes * (lam - 1)
    j = lam.prod()
    tr_c = (lam**2).sum()
    s_hand = mu * j ** (-2 / 3) * (1 - tr_c / (3 * lam**2)) + bulk * j * (j - 1) / lam**2  # principal S_ii
    f_def = np.diag(lam)[:, :, None]
    s = np.asarray(neo_hookean_pk2(jnp.asarray(f_def), mu, bulk))[:, :, 0]
    assert np.allclose(np.diag(s), s_hand, rtol=1e-12) and np.allclose(s - np.diag(np.diag(s)), 0, atol=1e-9)
    p = np.asarray(neo_hookean_pk1(jnp.asarray(f_def), mu, bulk))[:, :, 0]
    assert np.allclose(p, np.diag(lam * s_hand), rtol=1e-12)
    # nodal force f_a = V P ∂N_a/∂X with ∂N_a/∂X = ξ_a / (2h)·(1/...) at the centre: each face carries
    # total force P_ii · (face area) with the right sign, nothing from hourglass under homogeneous F
    f = np.asarray(internal_force(model, u))
    for i in range(3):
        plus = XI[:, i] > 0
        assert np.isclose(f[plus, i].sum(), lam[i] * s_hand[i] * h * h, rtol=1e-12)
        assert np.isclose(f[~plus, i].sum(), -lam[i] * s_hand[i] * h * h, rtol=1e-12)
    assert np.allclose(np.asarray(deformation_gradient(model, u))[0], np.diag(lam))


def test_force_is_gradient_of_strain_energy():
    nodes, conn = block(2, 1, 1, jitter=0.2)
    model = make_model(nodes, conn, mu=800.0, bulk=7000.0, density=1050.0, dt=1e-4, dtype=np.float64)
    u = np.random.default_rng(3).normal(scale=5e-4, size=nodes.shape)
    grad = np.asarray(jax.grad(lambda u: strain_energy(model, u))(jnp.asarray(u)))
    f = np.asarray(internal_force(model, u))
    assert np.allclose(grad, f, rtol=1e-9, atol=1e-12 * np.abs(f).max())


def _energy(model, mass, traj):
    u = np.asarray(traj.u)
    v = np.diff(u, axis=0) / model.dt
    ke = 0.5 * (np.asarray(mass)[None, :, None] * v**2).sum(axis=(1, 2))
    se = np.array([float(strain_energy(model, ui)) for ui in u[1:]])
    return ke + se


@pytest.mark.parametrize("damping", [0.0, 30.0])
def test_energy_conserved_without_damping_and_decays_with_it(damping):
    nodes, conn = block(3, 3, 2, h=0.005)
    bcs = BoundaryConditions.free(len(nodes))
    bcs = eqx.tree_at(lambda b: b.prescribed, bcs, np.tile(nodes[:, 2] < 1e-12, (3, 1)))
    model = make_model(nodes, conn, mu=1e3, bulk=2e4, density=1e3, dt=2e-5, damping=damping, bcs=bcs,
                       dtype=np.float64)
    u0 = np.zeros_like(nodes)
    u0[:, 0] = 2e-4 * (nodes[:, 2] / nodes[:, 2].max()) ** 2  # bend the free top sideways, release at rest
    traj = simulate_model(model, 6000, save_every=1, u0=u0)
    e = _energy(model, lumped_mass(model), traj)[::50]
    e0 = float(strain_energy(model, u0))
    if damping == 0:
        assert np.abs(e / e0 - 1).max() < 0.02
    else:
        assert e[-1] < 0.05 * e0
        assert np.all(np.diff(e) < 1e-3 * e0)  # decays (up to the scheme's tiny energy wobble)


def _jvp_fd(fun, x0, rel_h=1e-5):
    x0 = jnp.asarray(x0, jnp.float64)
    _, tangent = jax.jvp(fun, (x0,), (jnp.ones_like(x0),))
    h = rel_h * max(1.0, float(jnp.abs(x0).max()))
    fd = (fun(x0 + h) - fun(x0 - h)) / (2 * h)
    return float(tangent), float(fd)


@pytest.fixture(scope="module")
def pulled_block():
    """A block fixed at z=0, its top pulled by a Disp (POLY345) and loaded by a Force (RAMP)."""
    nodes, conn = block(3, 2, 3, h=0.004, jitter=0.1, seed=5)
    n = len(nodes)
    top, bottom = nodes[:, 2] > nodes[:, 2].max() - 1e-9, nodes[:, 2] < 1e-9
    prescribed = np.zeros((3, n), bool)
    prescribed[:, bottom] = True
    prescribed[2, top] = True
    disp = np.zeros((1, 3, n))
    disp[0, 2, top] = 1.5e-3
    force = np.zeros((1, 3, n))
    force[0, 0, top] = 2e-4
    bcs = BoundaryConditions(prescribed=prescribed, disp=disp, force=force, gravity=np.zeros((0, 3)),
                             gravity_mask=np.zeros((0, n)), disp_shapes=(int(LoadShape.POLY345),),
                             force_shapes=(int(LoadShape.RAMP),), gravity_shapes=())
    return make_model(nodes, conn, mu=3e3, bulk=1.5e5, density=1e3, dt=4e-5, total_time=0.02, damping=20.0,
                      bcs=bcs, dtype=np.float64)


@pytest.mark.parametrize("param", ["mu", "bulk", "damping", "disp", "force"])
def test_jvp_matches_central_differences(pulled_block, param):
    weights = jnp.asarray(np.random.default_rng(7).normal(size=(pulled_block.num_nodes, 3)))
    where = {
        "mu": lambda m: m.mu,
        "bulk": lambda m: m.bulk,
        "damping": lambda m: m.damping,
        "disp": lambda m: m.bcs.disp,
        "force": lambda m: m.bcs.force,
    }[param]
    base = where(pulled_block)

    def scalar(s):
        model = eqx.tree_at(where, pulled_block, base * s)
        return jnp.sum(weights * simulate_model(model, 400).u_final)

    jvp, fd = _jvp_fd(scalar, 1.0)
    assert abs(jvp) > 0
    assert abs(jvp - fd) <= 1e-5 * abs(fd), (jvp, fd)


def test_saved_frames():
    nodes, conn = block(1, 1, 2)
    model = make_model(nodes, conn, mu=1e3, bulk=2e4, density=1e3, dt=1e-4, dtype=np.float64,
                       bcs=eqx.tree_at(lambda b: b.prescribed, BoundaryConditions.free(len(nodes)),
                                       np.tile(nodes[:, 2] < 1e-9, (3, 1))))
    u0 = np.zeros_like(nodes)
    u0[:, 0] = 1e-4 * nodes[:, 2] / nodes[:, 2].max()
    every = simulate_model(model, 30, save_every=1, u0=u0)
    some = simulate_model(model, 31, save_every=10, u0=u0)
    assert every.u.shape == (30, len(nodes), 3) and some.u.shape == (3, len(nodes), 3)
    assert np.array_equal(np.asarray(some.steps), [10, 20, 30])
    assert np.allclose(np.asarray(some.u), np.asarray(every.u)[[9, 19, 29]])
    assert not np.allclose(np.asarray(some.u_final), np.asarray(some.u[-1]))  # 31st update kept too


def test_load_shapes():
    t = np.array([0.0, 0.05, 0.5, 1.0])
    assert np.allclose(load_amplitude(LoadShape.POLY345, t), 10 * t**3 - 15 * t**4 + 6 * t**5)
    assert np.allclose(load_amplitude(LoadShape.RAMP, t), t)
    assert np.allclose(load_amplitude(LoadShape.STEP, t), 1)
    assert np.allclose(load_amplitude(LoadShape.HILLY, t), t * np.exp(np.cos(4 * 3.14159 * t) - 1))
    assert np.allclose(load_amplitude(LoadShape.RAMPHOLD, t), [0, 0.5, 1, 1])


def test_gather_and_scatter_assembly_agree():
    nodes, conn = block(3, 2, 2, jitter=0.2)
    u = np.random.default_rng(4).normal(scale=1e-4, size=nodes.shape)
    f = [np.asarray(internal_force(make_model(nodes, conn, mu=1e3, bulk=5e4, density=1e3, dt=1e-4,
                                              dtype=np.float64, assembly=a), u)) for a in ("gather", "scatter")]
    assert np.allclose(f[0], f[1], rtol=1e-12, atol=1e-15)


# ---- the one integrator (jaxlips.fem.integrator), on a damped mass-spring


def _oscillator(dt, *, m=2.0e-3, k=5.0, alpha=3.0, u0=(1e-3, -2e-3, 5e-4)):
    """One node (a (3, 1) displacement) on a linear spring k, mass m, mass damping α: m ü + α m u̇ + k u = 0."""
    mass = jnp.full((1,), m)
    u0 = jnp.asarray(u0, jnp.float64)[:, None]

    def force(u, aux, n):
        return -k * u, aux

    init, step = central_difference(force, mass, alpha, dt)
    return init, step, u0, (m, k, alpha)


def _run_steps(step, state, n):
    out = [state.u]
    for i in range(n):
        state = step(state, jnp.asarray(i, jnp.int32))
        out.append(state.u)
    return state, np.stack([np.asarray(o) for o in out])  # (n + 1, 3, 1), u⁰ first


def test_central_difference_is_the_closed_form_recurrence():
    """u⁺ = A(−k u) + B u + C u⁻ is a linear recurrence: u_n = c₁ r₁ⁿ + c₂ r₂ⁿ with r the roots of
    r² − (B − kA) r − C = 0, fixed by u₀ and u₋₁ = u₀ (init starts at rest). A, B, C by hand."""
    dt, n = 1e-3, 400
    init, step, u0, (m, k, alpha) = _oscillator(dt)
    a = 1.0 / (m / dt**2 + alpha * m / (2 * dt))
    b, c = 2 * m * a / dt**2, alpha * m * a / (2 * dt) - m * a / dt**2
    assert np.allclose(np.asarray(central_difference_coefficients(jnp.asarray([m]), alpha, dt)), [[a], [b], [c]],
                       rtol=1e-14)
    r1, r2 = np.roots([1.0, -(b - k * a), -c])
    # u_{-1} = c1/r1 + c2/r2 = u0 and u_0 = c1 + c2
    c1 = (1 / r2 - 1) / (1 / r2 - 1 / r1)
    c2 = 1 - c1
    steps = np.arange(n + 1)
    closed = np.real(c1 * r1**steps + c2 * r2**steps)[:, None, None] * np.asarray(u0)[None]
    state, u = _run_steps(step, init(u0), n)
    assert np.abs(u - closed).max() < 1e-12 * np.abs(np.asarray(u0)).max()
    assert int(state.bad) == -1
    assert np.array_equal(np.asarray(state.u_prev), u[-2])


def test_central_difference_converges_to_the_damped_oscillator_at_second_order():
    """Against u(t) = e^{−αt/2}(a cos ω_d t + b sin ω_d t), ω_d² = k/m − α²/4, through u(0) = u(−Δt) = u₀
    (the integrator's rest start): the error over 3 periods falls 4× per halved Δt (central differences
    are second order) and stays below (ω Δt)² · ω t (the scheme's phase error is (ωΔt)²/24 per radian)."""
    init, step, u0, (m, k, alpha) = _oscillator(1.0)
    omega = np.sqrt(k / m)
    wd = np.sqrt(k / m - alpha**2 / 4)
    t_end = 3 * 2 * np.pi / wd
    errors = []
    for dt in (0.02 / omega, 0.01 / omega):
        n = int(round(t_end / dt))
        init, step, u0, _ = _oscillator(dt)
        _, u = _run_steps(step, init(u0), n)
        # fit b so that u(−Δt) = u(0): e^{αΔt/2}(cos ω_dΔt − b sin ω_dΔt) = 1
        bb = (np.cos(wd * dt) - np.exp(-alpha * dt / 2)) / np.sin(wd * dt)
        t = np.arange(n + 1) * dt
        exact = (np.exp(-alpha * t / 2) * (np.cos(wd * t) + bb * np.sin(wd * t)))[:, None, None] * np.asarray(u0)[None]
        err = np.abs(u - exact).max() / np.abs(np.asarray(u0)).max()
        assert err < (omega * dt) ** 2 * omega * t_end, (dt, err)
        errors.append(err)
    assert 3.5 < errors[0] / errors[1] < 4.5, errors
    # and the damping is there: the amplitude after 3 periods is e^{−α t/2} of the start, not 1
    assert abs(np.abs(u[-1]).max() / np.abs(np.asarray(u0)).max() - np.exp(-alpha * t_end / 2)) < 1e-2


def test_integrator_constrain_and_nonfinite_step():
    """``constrain`` sets the prescribed value at step n + 1; ``bad`` keeps the first non-finite step."""
    mass, dt = jnp.ones(2), 1e-2

    def force(u, aux, n):
        return jnp.where(n == 5, jnp.nan, -u), aux

    def constrain(u_next, n):
        return u_next.at[:, 1].set((n + 1) * 1e-3)

    init, step = central_difference(force, mass, 0.0, dt, constrain=constrain)
    state = init(jnp.zeros((3, 2)))
    for i in range(8):
        state = step(state, jnp.asarray(i, jnp.int32))
        if i < 5:
            assert np.allclose(np.asarray(state.u[:, 1]), (i + 1) * 1e-3)
    assert int(state.bad) == 5


def test_rollout_saves_every_k_steps_and_runs_the_extra_steps():
    """rollout with F frames of k steps and e extra steps = F·k + e consecutive steps from index 0, frame j
    saved after step (j + 1)·k − 1, exactly as a plain loop of ``step``."""
    dt, n_frames, k, extra = 1e-3, 4, 7, 3
    m, spring = 2e-3, 5.0
    mass = jnp.full((1,), m)

    def force(u, aux, n):  # aux: (number of calls, last step index seen)
        return -spring * u, (aux[0] + 1, n)

    init, step = central_difference(force, mass, 3.0, dt)
    s0 = init(jnp.asarray([1e-3, -2e-3, 5e-4])[:, None], (jnp.asarray(0, jnp.int32), jnp.asarray(-1, jnp.int32)))
    final, saved = jax.jit(lambda s: rollout(step, s, n_frames, k, lambda s, j: (s.u, s.aux[1], j),
                                             extra_steps=extra))(s0)
    u_saved, last_index, frame = saved
    assert u_saved.shape == (n_frames, 3, 1)
    assert np.array_equal(np.asarray(frame), np.arange(n_frames))
    assert np.array_equal(np.asarray(last_index), (np.arange(n_frames) + 1) * k - 1)
    assert int(final.aux[0]) == n_frames * k + extra and int(final.aux[1]) == n_frames * k + extra - 1

    state, loop = s0, []
    for i in range(n_frames * k + extra):
        state = step(state, jnp.asarray(i, jnp.int32))
        loop.append(np.asarray(state.u))
    tol = dict(rtol=0, atol=1e-12 * np.abs(np.asarray(s0.u)).max())  # jit vs eager: round-off only
    np.testing.assert_allclose(np.asarray(u_saved), np.stack(loop)[k - 1:n_frames * k:k], **tol)
    np.testing.assert_allclose(np.asarray(final.u), loop[-1], **tol)
    np.testing.assert_allclose(np.asarray(final.u_prev), loop[-2], **tol)
    # ... and not the state one step earlier or later (the frames are the right steps, not neighbours)
    assert np.abs(np.asarray(u_saved[0]) - loop[k]).max() > 1e-6 * np.abs(np.asarray(s0.u)).max()
    assert not np.allclose(np.asarray(final.u), np.asarray(u_saved[-1]))  # the extra steps did run


# ---- bad input


def test_inverted_element_is_refused_with_its_index():
    nodes, conn = block(2, 1, 1)
    conn[1] = conn[1][[4, 5, 6, 7, 0, 1, 2, 3]]  # mirror element 1
    with pytest.raises(MeshError, match=r"element 1 is inverted or degenerate \(det J = -"):
        make_model(nodes, conn, mu=1e3, bulk=5e4, density=1e3, dt=1e-4)


def test_unstable_time_step_is_refused_with_both_numbers():
    nodes, conn = block(1, 1, 1, h=0.001)
    # c = sqrt((K + 4μ/3)/ρ) = sqrt(2e5/1e3) = 14.1 m/s, edge 1 mm -> dt_crit = 7.07e-5 s
    with pytest.raises(UnstableTimeStepError) as err:
        make_model(nodes, conn, mu=1500.0, bulk=2e5 - 2000.0, density=1e3, dt=1e-4)
    msg = str(err.value)
    assert "time step 0.0001 s exceeds the critical time step 7.07e-05 s" in msg
    assert "shortest edge 0.001 m" in msg and "wave speed 14.1 m/s" in msg
    with pytest.warns(UserWarning, match="exceeds the critical time step"):
        make_model(nodes, conn, mu=1500.0, bulk=2e5 - 2000.0, density=1e3, dt=1e-4, check_time_step="warn")


def test_blow_up_is_reported_with_the_step():
    nodes, conn = block(2, 2, 2, h=0.001)
    bcs = eqx.tree_at(lambda b: b.prescribed, BoundaryConditions.free(len(nodes)), np.tile(nodes[:, 2] < 1e-9, (3, 1)))
    model = make_model(nodes, conn, mu=1e3, bulk=1e5, density=1e3, dt=3e-4, bcs=bcs, check_time_step="off",
                       dtype=np.float64)
    u0 = np.zeros_like(nodes)
    u0[:, 0] = 1e-5 * nodes[:, 2] / nodes[:, 2].max()
    with pytest.raises(SimulationError, match=r"the simulation produced NaN/inf at update \d+ \(t = "):
        simulate_model(model, 2000, u0=u0)


def test_float64_without_x64_is_a_clear_error(monkeypatch):
    nodes, conn = block(1, 1, 1)
    monkeypatch.setattr(jax.config, "read", lambda name: False if name == "jax_enable_x64" else None)
    with pytest.raises(ValueError, match="float64 needs 64-bit JAX"):
        make_model(nodes, conn, mu=1e3, bulk=5e4, density=1e3, dt=1e-4, dtype=np.float64)


def test_bad_parameters():
    nodes, conn = block(1, 1, 1)
    with pytest.raises(ValueError, match="mu must be positive and finite: element 0 has mu = -1"):
        make_model(nodes, conn, mu=-1.0, bulk=5e4, density=1e3, dt=1e-4)
    with pytest.raises(MeshError, match="element 0 refers to node"):
        make_model(nodes, conn + 100, mu=1.0, bulk=5e4, density=1e3, dt=1e-4)


def test_gravity_reaches_static_equilibrium():
    nodes, conn = block(2, 2, 2, h=0.005)
    n = len(nodes)
    bottom = nodes[:, 2] < 1e-9
    bcs = BoundaryConditions(prescribed=np.tile(bottom, (3, 1)), disp=np.zeros((0, 3, n)), force=np.zeros((0, 3, n)),
                             gravity=np.array([[0.0, 0.0, -9.81]]), gravity_mask=np.ones((1, n)),
                             disp_shapes=(), force_shapes=(), gravity_shapes=(int(LoadShape.STEP),))
    model = make_model(nodes, conn, mu=2e3, bulk=2e4, density=1e3, dt=5e-5, total_time=1.0, damping=200.0,
                       bcs=bcs, dtype=np.float64)
    u = np.asarray(simulate_model(model, 8000).u_final)
    f_int = np.asarray(internal_force(model, u))
    mass = np.asarray(lumped_mass(model))
    weight_free = 9.81 * mass[~bottom].sum()
    assert u[:, 2].min() < 0
    assert np.isclose(f_int[~bottom, 2].sum(), -weight_free, rtol=1e-3)
    assert np.isclose(f_int[bottom, 2].sum(), weight_free, rtol=1e-3)  # the reactions carry the weight
