"""Optical trap: the three Markov closures (FPE) against a small delayed Monte Carlo.

The delayed equations (paper eq. ``bl``) are simulated by Euler--Maruyama with
an exact history buffer (``langevin_check``); each Markov closure of
``fpe.models.closures`` is solved as a Fokker--Planck problem on the exact
(x, phi) reduction with Richardson extrapolation in dx.  At the paper's
feedback strength beta delta v0 = 10 the small-delay closure (paper eq.
``fl``) and the coarse-grained formula 2L/(v0^2 beta delta) are far from the
delayed dynamics; the self-consistent closure is close to it.

Run:  python docs/examples/03_closures_vs_delayed.py   (about 10 s; no files written)
"""

import langevin_check as lc
from fpe.models import OpticalTrapParameters
from fpe.models.solve import optical_trap_mfpt

params = OpticalTrapParameters(beta=10.0, L=100.0)  # the paper's defaults otherwise; x_min = -100
print(f"optical trap, beta = {params.beta}, L = {params.L}, v0 = {params.v0}, eta0 = {params.eta0}, "
      f"tau_r = {params.tau_r}, delta = {params.delay}")

mc = lc.simulate_first_passage(params, dynamics="delayed", n=400, dt=0.05, seed=1, x_min=params.x_min)
print(f"delayed Monte Carlo (n = {mc.n}, dt = 0.05): MFPT {mc.mfpt:.2f} +- {mc.sem:.2f} (s.e.m.)")

for closure in ("linear", "self-consistent", "coarse-grained"):
    res = optical_trap_mfpt(params, closure=closure, resolution="coarse")
    z = (res.mfpt - mc.mfpt) / mc.sem
    print(f"  FPE {closure:16s} MFPT {res.mfpt:8.2f}  (grid error ~{res.grid_error_estimate:.2f}; "
          f"{z:+6.1f} s.e.m. from the delayed MC)")
print(f"  paper eq. arrive  2L/(v0^2 beta delta) = {res.paper_formula:.2f}")
