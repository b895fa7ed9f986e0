"""1D drift-diffusion: MFPT and arrival-time density against the closed forms.

dX = v dt + sqrt(2 D) dW on [x_min, L], reflecting at x_min, absorbing at L,
started at x0 = 0.  This is the x-part of the coarse-grained model (paper eq.
``flf``).  The adjoint solve Q^T T = -1 gives the MFPT, the forward solve the
arrival-time density f(t) = flux into the sink; both are compared with
``fpe.analytic``.  Scharfetter--Gummel fluxes converge with order 2 in dx.

Run:  python docs/examples/01_free_diffusion_mfpt.py   (about 1 s; no files written)
"""

import numpy as np

import fpe
from fpe import analytic

v, D, L, x_min = 0.5, 1.0, 10.0, -30.0  # the wall changes the density by ~exp(-v |x_min| / D) = 3e-7

model = fpe.DriftDiffusionModel(
    coordinates=("x",),
    drift=lambda x: (v + 0.0 * x,),
    diffusion=lambda x: {(0, 0): D + 0.0 * x},
    name="drift-diffusion",
)
exact = float(analytic.drift_diffusion_mfpt(L=L, v=v, D=D, x0=0.0, x_min=x_min))
print(f"exact MFPT (reflecting wall at {x_min}): {exact:.10f}")

errors = []
for n in (100, 200, 400, 800):
    grid = fpe.Grid((fpe.uniform_axis("x", x_min, L, n),))
    gen = fpe.assemble_generator(grid, model, {"x": (fpe.Reflecting(), fpe.Absorbing("target"))})
    res = fpe.mean_first_passage_time(gen, {"x": 0.0}, moments=2)
    errors.append(abs(res.value - exact))
    print(f"n = {n:4d}: MFPT = {res.value:.10f}, error = {errors[-1]:.2e}, std = {res.std:.4f}")
orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
print("observed orders in dx:", np.round(orders, 2))

# Forward solve on the finest grid: density vs the closed form (no wall; see above).
dist = fpe.arrival_time_distribution(gen, {"x": 0.0}, survival_tol=1e-8)
f_exact = analytic.drift_diffusion_fpt_density(dist.t[1:], L=L, v=v, D=D, x0=0.0)
print(f"forward mean {dist.mean:.6f} (adjoint {res.value:.6f}); "
      f"max |f - f_exact| = {np.max(np.abs(dist.density[1:] - f_exact)):.2e} (peak {f_exact.max():.3f}); "
      f"mass balance {dist.mass_balance:.1e}")
