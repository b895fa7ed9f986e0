"""The application layer: the ``fpe`` command, run configuration and its settings schema, sweeps,
validation tables, the demo, the paper's figures and the plotting functions.

It sits on top of the engine (:mod:`fpe.engine`), the physics (:mod:`fpe.models`) and the Monte
Carlo (:mod:`langevin_check`); nothing below imports from here.
"""
