"""Design sweep: fingertip geometry and material x FEM over a parameter grid (``python -m fem sweep``).

One point = one fingertip design (any field of the CAD design file, by ``section.field``) and FEM options
(material, mesh size). Points that share a geometry and mesh size form one task: the CAD is built and checked,
meshed once (in a killable child), factorised once, and solved for the fingertip and fingerpad loads for every
material of the task. Tasks run on a local process pool (default) or a Dask distributed cluster; each finished
row is written atomically as its own file, so a re-run skips what is done and Ctrl-C keeps it.

Modules: :mod:`.grid` (the grid file and its points), :mod:`.point` (one task -> rows), :mod:`.engines`
(process pool, Dask), :mod:`.store` (rows on disk, the result tables), :mod:`.summary` (objective, markdown,
plots), :mod:`.run` (the command).
"""
