"""The in-process tests compile with XLA's classic CPU emitters (``CLASSIC_EMITTERS`` in conftest: their
compiles are 1.5-2x faster); a user's programs, and the processes the tests start, compile with the
product's emitters. The two must agree: the same coarse ``single`` scene (smooth damage; float32 as the
CLI runs it, and float64) simulated and differentiated (a JVP along the glue strength) in this process
and in a fresh one with the product's flags. Measured (max difference over the max): float64 1.5e-13 in
the gaps and 2.1e-12 in their tangents, float32 5.4e-5 and 6.6e-4; with ``JAXLIPS_TEST_EMITTERS=product``
(both processes on the product's emitters) all 0."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

CODE = """
import sys
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from jaxlips.lips.presets import scenario_scene
from jaxlips.lips.simulate import simulate


def run():
    out = {}
    for name, dtype in (("f32", jnp.float32), ("f64", jnp.float64)):
        scene = scenario_scene("single", "coarse", hard=False, evaporation_rate=100.0, dtype=dtype)[0]

        def gaps(g):
            return simulate(scene.with_parameters(glue_strength=g), duration=0.5, check_finite=False).gap

        g = jnp.asarray(0.1, dtype)
        gap, tangent = jax.jit(lambda g: jax.jvp(gaps, (g,), (jnp.ones_like(g),)))(g)
        out[name + "_gap"], out[name + "_tangent"] = np.asarray(gap, np.float64), np.asarray(tangent, np.float64)
    return out


if __name__ == "__main__":
    np.savez(sys.argv[1], **run())
"""


def test_the_in_process_codegen_agrees_with_the_products(tmp_path, in_process_xla_flags):
    if in_process_xla_flags:
        assert in_process_xla_flags not in os.environ.get("XLA_FLAGS", ""), "the processes tests start must not inherit it"
    ns = {"__name__": "codegen"}
    exec(compile(CODE, "codegen", "exec"), ns)  # noqa: S102
    here = ns["run"]()
    done = subprocess.run([sys.executable, "-c", CODE, str(tmp_path / "product.npz")], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    product = np.load(tmp_path / "product.npz")
    for key, rtol in (("f64_gap", 1e-10), ("f64_tangent", 1e-8), ("f32_gap", 2e-4), ("f32_tangent", 5e-3)):
        a, b = here[key], product[key]
        scale = np.abs(b).max()
        assert scale > 0, key
        err = np.abs(a - b).max() / scale
        print(f"{key}: max |in-process - product| / max |product| = {err:.2e}")
        assert err <= rtol, (key, err)
