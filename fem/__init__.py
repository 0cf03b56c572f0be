"""Linear-elastic FEM of the tactile fingertip: tet mesh -> scikit-fem P2 (or P2/P1) -> sensor pressure.

Data flows one way: ``fingertip_cad`` output (its contract: :mod:`fingertip_cad.fem_contract`) ->
:mod:`fem.surface_model` (STL + named patches, contract version checked) -> :mod:`fem.tet_mesher` (fTetWild in a
killable child, size limits) -> :mod:`fem.boundary_patches` (patches onto boundary facets) ->
:mod:`fem.elastic_model` (scikit-fem assembly, cached factorisations, :mod:`fem.linear_solver`) ->
:mod:`fem.sensor_contact` (bonded / unilateral mortar contact) and :mod:`fem.sensor_pressure` (reaction ->
pressure field) -> :mod:`fem.load_study` -> :mod:`fem.convergence`, :mod:`fem.verification`, :mod:`fem.figures`,
:mod:`fem.vtu_writer`, :mod:`fem.report_markdown` -> :mod:`fem.report` (``python -m fem report``);
:mod:`fem.sweep` runs the study over a design grid (``python -m fem sweep``). CLI: :mod:`fem.cli`.
Kept import-light: the mesher child process imports only :mod:`fem.tet_mesher`.
"""
