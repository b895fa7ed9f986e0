"""
Channel width of the optical trap: FPE on the (y, φ) reduction against the closed forms
========================================================================================

The y-equation of the optical trap involves only :math:`y` and the orientation
:math:`\\phi`, so the stationary channel statistics solve a two-dimensional stationary
Fokker–Planck problem (:func:`fpe.models.solve.optical_trap_channel`).  Without
feedback (:math:`\\beta = 0`) the exact stationary width is
:math:`v_0^2\\tau_r / (2\\eta_0(1 + \\eta_0\\tau_r)) + D_T/\\eta_0`, which is 7.5 times
smaller than the coarse-grained OU value :math:`D_\\mathrm{eff}/\\eta_0` and 15 times
smaller than the paper's eq. ``y2`` (see :doc:`../formulas`).  With feedback
(:math:`\\beta > 0`) both Markov closures keep a confined channel; the linear one
(eq. ``fl``, its intensity clipped at 0 as in the Monte Carlo) is the wider.

Run it from a clone with ``python docs/examples/04_channel_width.py``
(a few seconds; no files written).  The ``coarse`` preset is used for speed;
``resolution="default"`` or ``"fine"`` brings the :math:`\\beta = 0` value closer to
the exact 43.333.
"""

import matplotlib.pyplot as plt
import numpy as np

from fpe.app import plotting
from fpe.models import OpticalTrapParameters, formulas
from fpe.models.solve import optical_trap_channel

# %%
# Without feedback: exact, FPE and the closed forms
# -------------------------------------------------
# The closed forms are evaluated at t = 1e4 delta (eta0 t = 1000), i.e. in their
# long-time limit.

params = OpticalTrapParameters(beta=0.0)
stats = optical_trap_channel(params, closure="linear", resolution="coarse")
exact = formulas.exact_channel_width_y2_beta0(params)
ou = float(formulas.coarse_grained_channel_width_y2(params, 1e4))
paper = float(formulas.paper_channel_width_y2(params, 1e4))
print(f"beta = 0: FPE (y, phi) <y^2> = {stats.mean_y2:.3f} (grid error ~{stats.grid_error_estimate:.1e}, "
      f"order {stats.observed_order:.2f})")
print(f"          exact {exact:.3f}; coarse-grained OU {ou:.1f}; paper eq. y2 {paper:.1f}")

# %%
# With feedback: the two closures
# -------------------------------
# The linear closure's intensity :math:`1 + \beta\delta v_0\cos\phi` is negative
# for part of the orientations.  Unclipped, the y-trap would repel there and no
# stationary channel would exist; the model clips it at 0 (as the paper's delayed
# equations and the Monte Carlo do), so the trap is merely off for those headings
# and the channel is confined (tiny wall mass), wider than the self-consistent one,
# whose intensity is positive for every heading.

betas = (5.0, 10.0)
widths = {}
for beta in betas:
    for closure in ("linear", "self-consistent"):
        s = optical_trap_channel(OpticalTrapParameters(beta=beta), closure=closure, resolution="coarse")
        widths[beta, closure] = s.mean_y2
        print(f"beta = {beta:4.1f}, {closure:15s}: <y^2> = {s.mean_y2:8.3f}, rms width {np.sqrt(s.mean_y2):6.3f}, "
              f"probability in the outermost y-cells {s.wall_mass:.1e}")

# %%
# All values on one logarithmic axis
# ----------------------------------

labels = ["exact, β = 0", "FPE, β = 0", "OU, β = 0", "paper y2, β = 0"]
values = [exact, stats.mean_y2, ou, paper]
colors = ["0.3", plotting.OKABE_ITO[5], "0.6", "0.6"]
for beta in betas:
    for closure, color in (("self-consistent", plotting.OKABE_ITO[3]), ("linear", plotting.OKABE_ITO[6])):
        labels.append(f"{closure}, βσ = {beta:g}")
        values.append(widths[beta, closure])
        colors.append(color)
with plotting.paper_style():
    fig, ax = plt.subplots(figsize=(plotting.ONE_COLUMN * 1.5, 2.8), layout="constrained")
    ax.barh(range(len(values)), values, color=colors)
    ax.set_yticks(range(len(values)), labels=labels)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlim(left=10.0)
    ax.set_xlabel(r"stationary $\langle y^2\rangle$ ($\sigma^2$)")
plt.show()
