"""
Active Brownian particle: arrival-time density on the exact (x, φ) reduction
=============================================================================

The free ABP (paper eq. ``1``) moves with :math:`dx = v_0\\cos\\phi\\,dt + \\sqrt{2D_T}\\,dW_x`,
:math:`d\\phi = \\sqrt{2D_R}\\,dW_R`.  Arrival at the line :math:`x = L` depends on
:math:`x` and :math:`\\phi` only (:math:`y` never enters), so the first-passage problem
is exactly two-dimensional: :math:`\\phi` is a periodic axis, :math:`x` has a reflecting
wall at :math:`x_\\mathrm{min}` and an absorbing boundary at :math:`L`.  The forward
solve gives :math:`f(t)` (the flux into the sink); its :math:`\\int S\\,dt` must equal the
adjoint MFPT (duality), and the late-time decay rate :math:`f/S` must equal the
slowest relaxation rate of the generator.

Run it from a clone with ``python docs/examples/02_abp_arrival_times.py``
(a few seconds; no files written).
"""

import matplotlib.pyplot as plt
import numpy as np

import fpe
from fpe.app import plotting

v0, tau_r, d_trans = 1.0, 10.0, 0.1  # sigma/delta, delta, sigma^2/delta
d_rot = 1.0 / tau_r  # disk-like rotation: tau_r = 1 / D_R
L, x_min = 20.0, -20.0

model = fpe.DriftDiffusionModel(
    coordinates=("x", "phi"),
    drift=lambda x, phi: (v0 * np.cos(phi) + 0.0 * x, 0.0 * phi),
    diffusion=lambda x, phi: {(0, 0): d_trans + 0.0 * x, (1, 1): d_rot + 0.0 * phi},
    name="free ABP (x, phi)",
)
grid = fpe.Grid((fpe.uniform_axis("x", x_min, L, 200),
                 fpe.uniform_axis("phi", 0.0, 2 * np.pi, 48, periodic=True)))
gen = fpe.assemble_generator(grid, model, {"x": (fpe.Reflecting(), fpe.Absorbing("target")),
                                           "phi": fpe.Periodic()})
print(f"{gen.size} cells, M-matrix: {gen.is_m_matrix}")

# %%
# Adjoint and forward solves
# --------------------------
# The start is x = 0 with a uniform orientation (axes not named in ``start`` are uniform).

start = {"x": 0.0}
mfpt = fpe.mean_first_passage_time(gen, start, moments=2)
dist = fpe.arrival_time_distribution(gen, start, survival_tol=1e-7)
rate = fpe.slowest_relaxation_rate(gen)
print(f"adjoint MFPT {mfpt.value:.4f} +- {mfpt.std:.4f} (std); forward integral of S dt {dist.mean:.4f}")
print(f"median arrival {dist.quantile(0.5):.3f}; tail rate f/S {dist.tail_rate:.5f} "
      f"vs slowest relaxation rate {rate:.5f}")

# %%
# Density and survival
# --------------------
# The early peak is the particles that start facing the target; the exponential
# tail, with the slowest relaxation rate of the generator, is those that first
# have to turn round.

with plotting.paper_style():
    fig, (ax_f, ax_s) = plt.subplots(1, 2, figsize=(plotting.TWO_COLUMN, 2.6), layout="constrained")
    plotting.plot_arrival_density(ax_f, dist, label="FPE (x, φ)", color=plotting.OKABE_ITO[5])
    ax_f.axvline(mfpt.value, color="0.5", linestyle="--", linewidth=0.8, label="adjoint MFPT")
    ax_f.set_xscale("log")  # the early peak and the long tail on one axis
    ax_f.set_xlim(left=1.0)
    ax_f.set_xlabel(r"$t/\delta$")
    ax_f.set_ylabel(r"arrival-time density $f(t)$")
    ax_f.legend()
    plotting.plot_survival(ax_s, dist, label="FPE survival", color=plotting.OKABE_ITO[5])
    # exp(-rate t) through the median, drawn a factor 3 above the survival so that both lines show
    t_tail = dist.t[dist.t > dist.quantile(0.5)]
    ax_s.plot(t_tail, 3 * 0.5 * np.exp(-rate * (t_tail - dist.quantile(0.5))), color="0.5", linestyle=":",
              label=r"$\propto e^{-\lambda_1 t}$, slowest relaxation rate")
    ax_s.set_xlabel(r"$t/\delta$")
    ax_s.set_ylabel(r"survival $S(t)$")
    ax_s.legend()
plt.show()
