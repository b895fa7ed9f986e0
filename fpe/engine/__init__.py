"""The engine layer: grids, boundaries, drift-diffusion models as data, the finite-volume generator,
its solvers (forward propagation, adjoint MFPT / moments / splitting, spectra) and their results.

The engine knows nothing of the paper's models: it imports only numpy, scipy (and pyamg, findiff,
numba where a solver uses them) and itself.  Its public names are re-exported lazily by :mod:`fpe`.
"""
