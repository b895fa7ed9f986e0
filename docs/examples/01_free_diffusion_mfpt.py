"""
Drift–diffusion: MFPT and arrival-time density against the closed forms
=======================================================================

:math:`dX = v\\,dt + \\sqrt{2D}\\,dW` on :math:`[x_\\mathrm{min}, L]`, reflecting at
:math:`x_\\mathrm{min}`, absorbing at :math:`L`, started at :math:`x_0 = 0`.  This is the
x-part of the coarse-grained model (paper eq. ``flf``).  The adjoint solve
:math:`Q^\\top T = -1` gives the MFPT, the forward solve the arrival-time density
:math:`f(t)` (the flux into the sink); both are compared with :mod:`fpe.models.analytic`.
Scharfetter–Gummel fluxes converge with order 2 in :math:`\\Delta x`.

Run it from a clone with ``python docs/examples/01_free_diffusion_mfpt.py``
(about 2 s; no files written).
"""

import matplotlib.pyplot as plt
import numpy as np

import fpe
from fpe.app import plotting
from fpe.models import analytic

v, D, L, x_min = 0.5, 1.0, 10.0, -30.0  # the wall changes the density by ~exp(-v |x_min| / D) = 3e-7

model = fpe.DriftDiffusionModel(
    coordinates=("x",),
    drift=lambda x: (v + 0.0 * x,),
    diffusion=lambda x: {(0, 0): D + 0.0 * x},
    name="drift-diffusion",
)
exact = float(analytic.drift_diffusion_mfpt(L=L, v=v, D=D, x0=0.0, x_min=x_min))
print(f"exact MFPT (reflecting wall at {x_min}): {exact:.10f}")

# %%
# Adjoint MFPT on four grids
# --------------------------
# The error halves twice per grid doubling: the observed order is 2.

sizes = (100, 200, 400, 800)
errors = []
for n in sizes:
    grid = fpe.Grid((fpe.uniform_axis("x", x_min, L, n),))
    gen = fpe.assemble_generator(grid, model, {"x": (fpe.Reflecting(), fpe.Absorbing("target"))})
    res = fpe.mean_first_passage_time(gen, {"x": 0.0}, moments=2)
    errors.append(abs(res.value - exact))
    print(f"n = {n:4d}: MFPT = {res.value:.10f}, error = {errors[-1]:.2e}, std = {res.std:.4f}")
orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
print("observed orders in dx:", np.round(orders, 2))

# %%
# Forward density on the finest grid
# ----------------------------------
# The density is compared with the closed form without a wall (the wall's effect
# is ~3e-7, see above).  The forward mean differs from the adjoint one by ~3e-4
# relative: that is the adaptive BDF2 error control (``rtol=1e-4``), not the
# spatial discretisation (see :doc:`../numerics`).

dist = fpe.arrival_time_distribution(gen, {"x": 0.0}, survival_tol=1e-8)
f_exact = analytic.drift_diffusion_fpt_density(dist.t[1:], L=L, v=v, D=D, x0=0.0)
print(f"forward mean {dist.mean:.6f} (adjoint {res.value:.6f}); "
      f"max |f - f_exact| = {np.max(np.abs(dist.density[1:] - f_exact)):.2e} (peak {f_exact.max():.3f}); "
      f"mass balance {dist.mass_balance:.1e}")

with plotting.paper_style():
    fig, (ax_err, ax_f) = plt.subplots(1, 2, figsize=(plotting.TWO_COLUMN, 2.6), layout="constrained")
    h = (L - x_min) / np.array(sizes)
    plotting.plot_convergence(ax_err, h, errors, label="FPE, adjoint MFPT")
    # the second-order guide, drawn a factor 3 below the data so that both lines show
    ax_err.plot(h, errors[0] / 3 * (h / h[0]) ** 2, color="0.5", linestyle=":", label=r"$\propto \Delta x^2$")
    ax_err.set_xlabel(r"cell width $\Delta x$")
    ax_err.set_ylabel(r"$|T_h - T_\mathrm{exact}|$")
    ax_err.legend()
    ax_f.plot(dist.t[1:], f_exact, color="0.6", linewidth=2.5, label="closed form")
    plotting.plot_arrival_density(ax_f, dist, label=f"FPE, n = {sizes[-1]}", color=plotting.OKABE_ITO[6])
    ax_f.set_xlim(0, 80)
    ax_f.set_xlabel(r"$t$")
    ax_f.set_ylabel(r"arrival-time density $f(t)$")
    ax_f.legend()
plt.show()
