"""The sticky lips: a mouth mesh, its saliva, moisture and muscles, the scene, its simulation, presets.

Modules: :mod:`~jaxlips.lips.constants` (materials and the paper's values), :mod:`~jaxlips.lips.mesh`
(the procedural mouth), :mod:`~jaxlips.lips.saliva` (breaking saliva and the glue pattern),
:mod:`~jaxlips.lips.moisture` (evaporation), :mod:`~jaxlips.lips.muscles`,
:mod:`~jaxlips.lips.slit_inertia` (the slit row's added inertia), :mod:`~jaxlips.lips.parameters`
(what can be fitted, one pytree), :mod:`~jaxlips.lips.scene` (the scene), :mod:`~jaxlips.lips.timestep`,
:mod:`~jaxlips.lips.simulate` (running it), :mod:`~jaxlips.lips.openings` (openings read off the
state) and :mod:`~jaxlips.lips.presets` (the paper's three animations).
"""
