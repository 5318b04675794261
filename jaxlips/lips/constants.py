"""The lip model's physical constants, in one place (SI units: m, kg, s, Pa).

Materials (Leach & Maddock 2018, Table 1; ``shared/docs/PAPER.md``): tissue and saliva are
neo-Hookean (:class:`~jaxlips.fem.materials.NeoHookean`). The glue strengths are the paper's
hand-set values; the visible gap is what a camera and the analysis' median blur still resolve.
"""

from __future__ import annotations

from jaxlips.fem.materials import NeoHookean

__all__ = [
    "TISSUE_MATERIAL",
    "SALIVA_MATERIAL",
    "DAMPING",
    "HG_KAPPA",
    "GLUE_STRENGTH",
    "PATCH_GLUE_STRENGTH",
    "PATCH_WIDTH",
    "DEFAULT_LAMBDA_MAX",
    "DEFAULT_TAU",
    "BREAK_FILTER_TIME",
    "VISIBLE_GAP",
]

#: Lip tissue: μ = 800 Pa, K = 7000 Pa, ρ = 1050 kg/m³.
TISSUE_MATERIAL = NeoHookean(mu=800.0, bulk=7000.0, density=1050.0)
#: Saliva: μ = 7700 Pa, K = 191000 Pa, ρ = 1050 kg/m³ (much stiffer than the tissue).
SALIVA_MATERIAL = NeoHookean(mu=7700.0, bulk=191000.0, density=1050.0)
#: Mass-proportional damping α (1/s).
DAMPING = 80.0
#: Hourglass coefficient κ (NiftySim's ``HGKappa``).
HG_KAPPA = 0.075
#: The paper's glue strength of a single opening (dimensionless): the ``single`` preset's uniform glue.
GLUE_STRENGTH = 0.08
#: The paper's central glue of a double opening, on a central patch of width :data:`PATCH_WIDTH` (m).
PATCH_GLUE_STRENGTH = 0.18
PATCH_WIDTH = 4e-3
#: λ_max: λ_c = 1 + (λ_max − 1) g s. Calibrated so that the paper's glue values give its behaviour
#: (:mod:`jaxlips.lips.scene`).
DEFAULT_LAMBDA_MAX = 1.8
#: Damage temperature τ (stretch units), the smallest at which forward-mode derivatives through the
#: breaking agree with central differences to ≤ 1e-4 (:mod:`jaxlips.lips.scene`).
DEFAULT_TAU = 0.03
#: T_f (s): the saliva breaks on its stretch low-pass filtered over this time (first order), not on
#: the stretch of each step (:mod:`jaxlips.lips.saliva`): long against the layer's thickness
#: vibration (a period of ~1.3 ms at the coarse mesh's default step, ≤ 0.1 ms in the reference), short
#: against a frame (16.7 ms at 60 fps).
BREAK_FILTER_TIME = 3e-3
#: The smallest gap between the lips (m) a camera and the analysis' median blur resolve: the soft
#: metrics' visibility threshold (:mod:`jaxlips.render.profile`) and the state's "open" test
#: (:mod:`jaxlips.lips.openings`).
VISIBLE_GAP = 5e-4
