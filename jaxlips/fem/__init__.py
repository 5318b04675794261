"""Finite elements: TLED for 8-node hexahedra, as NiftySim's CPU solver.

Modules: :mod:`~jaxlips.fem.hexahedra` (geometry), :mod:`~jaxlips.fem.materials` (neo-Hookean),
:mod:`~jaxlips.fem.loads` (NiftySim load shapes), :mod:`~jaxlips.fem.model` (the model and its
constraints), :mod:`~jaxlips.fem.kernels` (forces, energy, masses), :mod:`~jaxlips.fem.integrator`
(the one central-difference integrator) and :mod:`~jaxlips.fem.dynamics` (a NiftySim model's run).
"""
