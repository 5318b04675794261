"""jaxlips: a differentiable, physically-based simulator of sticky lips.

Units are SI throughout: metres, kilograms, seconds, pascals (so forces in newtons, densities in
kg/m³, damping in 1/s). Node order of hexahedra is VTK_HEXAHEDRON.

The lip pipeline, mesh → scene → simulate → metrics::

    import jaxlips
    mesh = jaxlips.mouth_mesh("coarse")                        # the procedural mouth (LipMesh)
    scene = jaxlips.make_scene(mesh, glue_strength=0.08, evaporation_rate=50.0)
    traj = jaxlips.simulate(scene, duration=0.5)               # one state per frame at scene.fps
    outline = jaxlips.MouthOutline.of(scene.mesh)
    m = jaxlips.profile_metrics(outline, traj.positions()[-1], traj.damage[-1])   # area, width, ...
    frames = jaxlips.render_frames(scene.mesh, *traj.with_rest()[:2])             # BGR images

Presets: ``scenario_scene("single", mesh)``. Parameters: :class:`LipParameters`
(``scene.with_parameters(glue_strength=0.1)``). NiftySim models: ``read_niftysim(path)``,
``make_model(...)``, ``simulate_model(model)``. Packages: :mod:`jaxlips.fem` (TLED),
:mod:`jaxlips.lips` (the lips), :mod:`jaxlips.render`, :mod:`jaxlips.io`, :mod:`jaxlips.cli`.

Everything but the errors is imported on first use (PEP 562), so that ``import jaxlips`` and
``jaxlips --help`` do not import jax, OpenCV or matplotlib.

Importing jaxlips turns off one XLA CPU fusion (``--xla_cpu_experimental_ynn_fusion_type=-reduce``)
unless ``XLA_FLAGS`` already sets that option: in jax 0.10 the YNNPACK reduce fusion returns wrong
float32 results for multiply-then-reduce over a middle axis on large arrays (measured here: errors of
order 1 at 25,600 elements). It only takes effect if jaxlips is imported before JAX starts its CPU
backend; the solver's kernels avoid that pattern either way. The option goes first, see
:mod:`jaxlips.xla_flags` (whose ``merged`` puts it into a worker's own flags).
"""

import os as _os

from .xla_flags import merged as _merged_xla_flags  # noqa: E402

_os.environ["XLA_FLAGS"] = _merged_xla_flags(_os.environ.get("XLA_FLAGS"))

from .errors import JaxlipsError as JaxlipsError  # noqa: E402
from .errors import MeshError as MeshError  # noqa: E402
from .errors import ModelFileError as ModelFileError  # noqa: E402
from .errors import OutputError as OutputError  # noqa: E402
from .errors import SimulationError as SimulationError  # noqa: E402
from .errors import UnstableTimeStepError as UnstableTimeStepError  # noqa: E402
from .lazy_exports import lazy_exports  # noqa: E402

_LAZY = {
    # mesh
    "LipMesh": "lips.mesh",
    "mouth_mesh": "lips.mesh",
    # scene
    "Scene": "lips.scene",
    "make_scene": "lips.scene",
    "LipParameters": "lips.parameters",
    "Scenario": "lips.presets",
    "SCENARIOS": "lips.presets",
    "scenario_scene": "lips.presets",
    "GlueProfile": "lips.glue_profile",
    "profile_glue": "lips.glue_profile",
    "stable_time_step": "lips.timestep",
    "frame_time_step": "lips.timestep",
    # simulate
    "SceneTrajectory": "lips.simulate",
    "simulate": "lips.simulate",
    "open_segments": "lips.openings",
    "count_openings": "lips.openings",
    # render and metrics
    "Camera": "render.camera",
    "natural_box": "render.camera",
    "render_frame": "render.painter",
    "render_frames": "render.painter",
    "MouthOutline": "render.outline",
    "PROFILE_METRICS": "render.profile",
    "profile_metrics": "render.profile",
    "raster_mask": "render.raster",
    "raster_metrics": "render.raster",
    "write_video": "io.video",
    # NiftySim models (TLED)
    "TLEDModel": "fem.model",
    "BoundaryConditions": "fem.model",
    "make_model": "fem.model",
    "critical_time_step": "fem.model",
    "internal_force": "fem.kernels",
    "lumped_mass": "fem.kernels",
    "strain_energy": "fem.kernels",
    "Trajectory": "fem.dynamics",
    "simulate_model": "fem.dynamics",
    "NeoHookean": "fem.materials",
    "LoadShape": "fem.loads",
    "read_niftysim": "io.niftysim",
}


__getattr__, __dir__ = lazy_exports(__name__, _LAZY)


__version__ = "0.1.0"
