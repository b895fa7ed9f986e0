"""Channel width <y^2> of the optical trap: FPE on the (y, phi) reduction vs the closed forms.

The y-equation of the optical trap involves only y and the orientation phi,
so the stationary channel statistics solve a two-dimensional stationary
Fokker--Planck problem (``fpe.models.solve.optical_trap_channel``).  Without
feedback (beta = 0) the exact stationary width is
v0^2 tau_r / (2 eta0 (1 + eta0 tau_r)) + D_T/eta0, which is 7.5 times smaller
than the coarse-grained OU value D_eff/eta0 and 15 times smaller than the
paper's eq. ``y2`` (see docs/formulas.md).  With feedback (beta > 0) the
small-delay closure loses the channel; the self-consistent one keeps it.

Run:  python docs/examples/04_channel_width.py   (a few seconds; no files written)
"""

import numpy as np

from fpe import formulas
from fpe.models import OpticalTrapParameters
from fpe.models.solve import optical_trap_channel

params = OpticalTrapParameters(beta=0.0)
# long-time limits of the closed forms: t = 1e4 delta (eta0 t = 1000)
stats = optical_trap_channel(params, closure="linear", resolution="coarse")
exact = formulas.exact_channel_width_y2_beta0(params)
ou = float(formulas.coarse_grained_channel_width_y2(params, 1e4))
paper = float(formulas.paper_channel_width_y2(params, 1e4))
print(f"beta = 0: FPE (y, phi) <y^2> = {stats.mean_y2:.3f} (grid error ~{stats.grid_error_estimate:.1e}, "
      f"order {stats.observed_order:.2f})")
print(f"          exact {exact:.3f}; coarse-grained OU {ou:.1f}; paper eq. y2 {paper:.1f}")

for beta in (5.0, 10.0):
    for closure in ("linear", "self-consistent"):
        s = optical_trap_channel(OpticalTrapParameters(beta=beta), closure=closure, resolution="coarse")
        print(f"beta = {beta:4.1f}, {closure:15s}: <y^2> = {s.mean_y2:8.3f}, rms width {np.sqrt(s.mean_y2):6.3f}, "
              f"probability in the outermost y-cells {s.wall_mass:.1e}")
# The small-delay closure's intensity 1 + beta delta v0 cos(phi) is negative for part of the
# orientations, where the y-trap becomes repulsive: its "width" is set by the truncated domain
# (large wall mass).  The self-consistent closure keeps the intensity positive.
