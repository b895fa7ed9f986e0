"""Photon nudging (true orientation): how weak translational noise D_T moves the capture time.

The (rho, chi) reduction is solved over a ladder of D_T values; with
``--cartesian N [N ...]`` the full (x, y, phi) solve on uniform N x N x 32 grids
is run beside it, and with ``--mc N`` the independent Monte Carlo of
``nudging_absorbing_mc.py``.  Geometry: alpha0 = 30 deg, L = 20, R_c = 1, an
absorbing outer circle at R_out = 25 (the cross-check configuration of
docs/models.md).  ``--paper`` instead prints the paper's set-up (reflecting
circle at R_out = 50) for alpha0 = 15, 30, 45 deg at D_T = 0, 0.001 and the
Stokes--Einstein value sigma^2 D_R / 3 = 1/(3 tau_R).

Each result is printed as one JSON line as soon as it is computed.

Run::

    python benchmarks/nudging_translational_noise.py
    python benchmarks/nudging_translational_noise.py --d-trans 0.005 0.01 --cartesian 100 150 200
    python benchmarks/nudging_translational_noise.py --d-trans 0.001 0.005 --mc 80000
    python benchmarks/nudging_translational_noise.py --paper
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from pathlib import Path

from fpe import mean_first_passage_time
from fpe.models.parameters import PhotonNudgingParameters
from fpe.models.photon_nudging import NudgingResolution, photon_nudging_generator, photon_nudging_mfpt

LADDER = (0.0, 0.001, 0.0025, 0.005, 0.01, 0.02, 0.04)


def _emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


def rho_chi(params: PhotonNudgingParameters) -> dict:
    """(rho, chi) at n_rho = 512, 128 angles (converged to ~0.1 %, docs/models.md)."""
    r = photon_nudging_mfpt(params, resolution=NudgingResolution(512, 128, 16), extrapolate=False, moments=1)
    return {"mfpt": r.mfpt, "p_target": r.result.splitting["target"], "wall_s": r.wall_s}


def cartesian(params: PhotonNudgingParameters, n: int) -> dict:
    """(x, y, phi) on a uniform n x n x 32 grid, AMG-BiCGSTAB."""
    start = time.perf_counter()
    gen = photon_nudging_generator(params, coords="x,y,phi", resolution=NudgingResolution(16, 32, n))
    r = mean_first_passage_time(gen, {"x": 0.0, "y": 0.0}, moments=1, method="amg")
    return {"mfpt": r.value, "p_target": r.splitting["target"], "cells": int(gen.matrix.shape[0]),
            "wall_s": time.perf_counter() - start}


def _mc_module():
    path = Path(__file__).with_name("nudging_absorbing_mc.py")
    spec = importlib.util.spec_from_file_location("nudging_absorbing_mc", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--d-trans", type=float, nargs="+", default=list(LADDER), help="D_T values (sigma^2/delta)")
    ap.add_argument("--cartesian", type=int, nargs="*", default=[], help="(x, y, phi) grid sizes n")
    ap.add_argument("--mc", type=int, default=0, help="Monte Carlo particles (0: none)")
    ap.add_argument("--mc-dt", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--paper", action="store_true", help="reflecting R_out = 50, alpha0 = 15/30/45 instead")
    args = ap.parse_args()
    if args.paper:
        for alpha0 in (15.0, 30.0, 45.0):
            for d_t in (0.0, 0.001, 1.0 / (3.0 * 65.0)):
                r = photon_nudging_mfpt(PhotonNudgingParameters(alpha0_deg=alpha0, d_trans=d_t))
                _emit({"solve": "rho,chi", "alpha0_deg": alpha0, "d_trans": d_t, "mfpt": r.mfpt,
                       "grid_error_estimate": r.grid_error_estimate})
        return
    for d_t in args.d_trans:
        params = PhotonNudgingParameters(outer_radius=25.0, outer_boundary="absorbing", d_trans=d_t)
        ref = rho_chi(params)
        _emit({"solve": "rho,chi", "d_trans": d_t, **ref})
        for n in args.cartesian:
            out = cartesian(params, n)
            _emit({"solve": "x,y,phi", "d_trans": d_t, "n": n, **out, "rel": out["mfpt"] / ref["mfpt"] - 1.0})
        if args.mc:
            mc = _mc_module().simulate(params, n=args.mc, dt=args.mc_dt, seed=args.seed)
            _emit({"solve": "mc", **mc, "z": (mc["mfpt"] - ref["mfpt"]) / mc["sem"]})


if __name__ == "__main__":
    main()
