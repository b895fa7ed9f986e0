"""Active Brownian particle on the exact (x, phi) reduction: arrival-time density at x = L.

The free ABP (paper eq. ``1``) moves with dx = v0 cos(phi) dt + sqrt(2 D_T) dW_x,
dphi = sqrt(2 D_R) dW_R.  Arrival at the line x = L depends on x and phi only
(y never enters), so the first-passage problem is exactly two-dimensional:
phi is a periodic axis, x has a reflecting wall at x_min and an absorbing
boundary at L.  The forward solve gives f(t) (the flux into the sink); its
integral of S dt must equal the adjoint MFPT (duality), and the late-time
decay rate of f must equal the slowest relaxation rate of the generator.

Run:  python docs/examples/02_abp_arrival_times.py   (a few seconds; the figure goes
to a temporary directory, or to $FPE_EXAMPLE_OUT if that is set)
"""

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np

import fpe
from fpe import plotting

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

start = {"x": 0.0}  # phi uniform (axes not given are uniform)
mfpt = fpe.mean_first_passage_time(gen, start, moments=2)
dist = fpe.arrival_time_distribution(gen, start, survival_tol=1e-7)
rate = fpe.slowest_relaxation_rate(gen)
print(f"adjoint MFPT {mfpt.value:.4f} +- {mfpt.std:.4f} (std); forward integral of S dt {dist.mean:.4f}")
print(f"median arrival {dist.quantile(0.5):.3f}; tail rate f/S {dist.tail_rate:.5f} "
      f"vs slowest relaxation rate {rate:.5f}")

out = Path(os.environ.get("FPE_EXAMPLE_OUT") or tempfile.mkdtemp(prefix="fpe-example-"))
with plotting.paper_style():
    fig, ax = plt.subplots()
    plotting.plot_arrival_density(ax, dist, label="FPE (x, phi)")
    ax.set_xlabel(r"$t/\delta$")
    ax.set_ylabel(r"$f(t)$")
    ax.legend()
    written = plotting.savefig(fig, out / "abp_arrival_density", formats=("png",))
    plt.close(fig)
print("figure:", *written)
