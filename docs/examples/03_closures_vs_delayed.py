"""
Optical trap: the three Markov closures against a small delayed Monte Carlo
============================================================================

The delayed equations (paper eq. ``bl``) are simulated by Euler–Maruyama with an
exact history buffer (:mod:`langevin_check`); each Markov closure of
:mod:`fpe.models.closures` is solved as a Fokker–Planck problem on the exact
:math:`(x, \\phi)` reduction with Richardson extrapolation in :math:`\\Delta x`.  At
the paper's feedback strength :math:`\\beta\\delta v_0 = 10` the small-delay closure
(paper eq. ``fl``) and the coarse-grained formula :math:`2L/(v_0^2\\beta\\delta)` are far
from the delayed dynamics; the self-consistent closure is close to it.  Why the
closures differ is the subject of :doc:`../theory`; the full comparison at the
paper's parameters is in :doc:`../validation`.

Run it from a clone with ``python docs/examples/03_closures_vs_delayed.py``
(about 10 s; no files written).
"""

import matplotlib.pyplot as plt
import numpy as np

import langevin_check as lc
from fpe.app import plotting
from fpe.models import OpticalTrapParameters
from fpe.models.solve import optical_trap_mfpt

params = OpticalTrapParameters(beta=10.0, L=100.0)  # the paper's defaults otherwise; x_min = -100
print(f"optical trap, beta = {params.beta}, L = {params.L}, v0 = {params.v0}, eta0 = {params.eta0}, "
      f"tau_r = {params.tau_r}, delta = {params.delay}")

# %%
# Delayed Monte Carlo and the three closures
# ------------------------------------------
# 400 particles at dt = 0.05 give a standard error of ~6 %; the reflecting wall at
# x_min is the same as the FPE domain's.

mc = lc.simulate_first_passage(params, dynamics="delayed", n=400, dt=0.05, seed=1, x_min=params.x_min)
print(f"delayed Monte Carlo (n = {mc.n}, dt = 0.05): MFPT {mc.mfpt:.2f} +- {mc.sem:.2f} (s.e.m.)")

closures = ("linear", "self-consistent", "coarse-grained")
fpe_mfpt = {}
for closure in closures:
    res = optical_trap_mfpt(params, closure=closure, resolution="coarse")
    fpe_mfpt[closure] = res.mfpt
    z = (res.mfpt - mc.mfpt) / mc.sem
    print(f"  FPE {closure:16s} MFPT {res.mfpt:8.2f}  (grid error ~{res.grid_error_estimate:.2f}; "
          f"{z:+6.1f} s.e.m. from the delayed MC)")
print(f"  paper eq. arrive  2L/(v0^2 beta delta) = {res.paper_formula:.2f}")

# %%
# The delayed arrival times against the closures' means
# -----------------------------------------------------
# Most of the delayed mean is carried by the long tail of particles that start
# with the wrong heading; the linear and coarse-grained closures sit near the
# early peak.

styles = {"linear": "--", "self-consistent": "-", "coarse-grained": ":"}
with plotting.paper_style():
    fig, ax = plt.subplots(figsize=(plotting.ONE_COLUMN * 1.5, 2.6), layout="constrained")
    bins = np.geomspace(max(mc.times.min(), 1.0), mc.times.max(), 30)
    plotting.plot_mc_histogram(ax, mc.times, bins=bins, n_total=mc.n, label=f"delayed MC, n = {mc.n}")
    ax.axvspan(mc.mfpt - mc.sem, mc.mfpt + mc.sem, color=plotting.OKABE_ITO[2], alpha=0.25, linewidth=0,
               label="delayed MC mean ± 1 s.e.m.")
    for color, closure in zip(plotting.color_cycle(3), closures, strict=True):
        ax.axvline(fpe_mfpt[closure], color=color, linestyle=styles[closure], label=f"FPE {closure}")
    ax.set_xscale("log")
    ax.set_xlabel(r"arrival time $t/\delta$")
    ax.set_ylabel("density")
    ax.legend(fontsize=6)
plt.show()
