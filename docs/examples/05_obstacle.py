"""
Photon nudging past an obstacle: capture probability and mean time, FPE against Monte Carlo
============================================================================================

A reflecting disk stands between the start (0, 0) and the target disk at
(L, 0); the outer circle R_out around the target absorbs.  The particle is
nudged (true orientation: speed v0 (1 + f0 (alpha0 - alpha)/alpha0) while its
heading is within alpha0 of the target direction) and has to slide round the
disk or turn away from it.  The shapes are data (:mod:`fpe.engine.geometry`): the
same :class:`~fpe.engine.geometry.Geometry` goes to the (x, y, phi) Fokker--Planck
generator (the disk's cells inactive; next to it the lattice jumps use the
velocity with its component into the disk removed, so particles slide) and to
the Monte Carlo (:mod:`langevin_check.obstacles`: a particle that ends a step
inside is put back on the surface, or mirrored when D_T > 0).  Two FPE grids
show the first-order convergence of the plane transport.

Run it from a clone with ``python docs/examples/05_obstacle.py``
(about half a minute; no files written).
"""

import matplotlib.pyplot as plt
import numpy as np

import fpe
from fpe.app import plotting
from fpe.engine.geometry import Disk, Geometry
from fpe.models.parameters import PhotonNudgingParameters
from fpe.models.photon_nudging import NudgingResolution, photon_nudging_generator
from langevin_check.obstacles import simulate_geometry

params = PhotonNudgingParameters(alpha0_deg=45.0, L=6.0, capture_radius=1.0, d_trans=0.005, outer_radius=10.0,
                                 outer_boundary="absorbing")
geometry = Geometry(obstacles=(Disk(3.0, 0.0, 1.0),))

# %%
# The FPE on two grids and the Monte Carlo
# ----------------------------------------
# ``splitting["target"]`` is the capture probability, ``mfpt`` the mean time to
# either the target or the outer circle.

fpe_rows = []
for n_xy in (24, 48):
    gen = photon_nudging_generator(params, coords="x,y,phi", resolution=NudgingResolution(8, 24, n_xy),
                                   geometry=geometry)
    r = fpe.mean_first_passage_time(gen, {"x": 0.0, "y": 0.0}, moments=1, wall_diagnostics=False, method="amg")
    fpe_rows.append((n_xy, gen.size, r.value, r.splitting["target"]))
    print(f"FPE n_xy = {n_xy:3d} ({gen.size} cells): mean time {r.value:7.2f}, "
          f"capture probability {r.splitting['target']:.4f}")
mc = simulate_geometry(params, geometry, n=1500, dt=0.1, seed=5, orientation="true")
print(f"Monte Carlo N = {mc.n}, dt = {mc.dt}: mean time {mc.mfpt:7.2f} +- {mc.sem:.2f}, "
      f"capture probability {mc.splitting['target']:.4f} +- {mc.splitting_se['target']:.4f}")

# %%
# Mean exit time by start point
# -----------------------------
# The backward solve gives the mean exit time from every start cell; averaged
# over the heading it shows the disk's shadow: behind it the particles must
# first get round it, next to the target or the outer circle they leave soon.

# The finer grid's field; NaN inside the disk and in the absorbing regions (all headings alike).
inside = np.all(np.isnan(r.field), axis=2)
field = np.where(inside, np.nan, np.nanmean(np.where(np.isnan(r.field), 0.0, r.field), axis=2))
x_axis, y_axis = gen.grid.axes[0], gen.grid.axes[1]
with plotting.paper_style():
    fig, (ax_map, ax_bar) = plt.subplots(1, 2, figsize=(plotting.TWO_COLUMN, 2.8), layout="constrained",
                                         gridspec_kw={"width_ratios": [1.3, 1.0]})
    mesh = ax_map.pcolormesh(x_axis.edges, y_axis.edges, np.ma.masked_invalid(field).T, cmap="viridis",
                             shading="flat")
    fig.colorbar(mesh, ax=ax_map, label=r"mean exit time $T(x, y)/\delta$")
    for shape, style in ((plt.Circle((3.0, 0.0), 1.0), "w"), (plt.Circle((6.0, 0.0), 1.0), "r"),
                         (plt.Circle((6.0, 0.0), 10.0), "0.3")):
        shape.set(fill=False, edgecolor=style, linewidth=0.8)
        ax_map.add_patch(shape)
    ax_map.plot(0.0, 0.0, "w+")
    ax_map.set_aspect("equal")
    ax_map.set_xlabel(r"$x/\sigma$")
    ax_map.set_ylabel(r"$y/\sigma$")
    labels = [f"FPE {n}" for n, *_ in fpe_rows] + ["MC"]
    values = [row[3] for row in fpe_rows] + [mc.splitting["target"]]
    errors = [0.0] * len(fpe_rows) + [mc.splitting_se["target"]]
    ax_bar.bar(labels, values, yerr=errors, color=[plotting.OKABE_ITO[5]] * len(fpe_rows) + [plotting.OKABE_ITO[1]])
    ax_bar.set_ylabel("capture probability")
plt.show()
