"""Compact Langevin Monte Carlo that cross-checks the Fokker--Planck solvers of :mod:`fpe`."""
