"""Engine benchmark: 2D active Brownian particle first passage, fpe vs fplanck, FiPy, py-pde.

    dp/dt = -d/dx[a(phi) p] + D_R d^2p/dphi^2,   a(phi) = v0 cos(phi) + b v0^2 cos(phi)^2,

x in [-50, 100] (reflecting at -50, absorbing at 100), phi periodic, start x = 0 with phi
uniform.  Reports the mean first-passage time (MFPT) and the arrival-time density f(t)
against a converged reference computed by fpe itself (fine grids + Richardson
extrapolation), with wall times and peer/fpe time ratios at equal or better accuracy.
Peers are optional (guarded imports); see benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
import warnings

import numpy as np

import fpe
from fpe.engine.grid import uniform_axis

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")

V0, D_R, B = 1.0, 1.0 / 65.0, 0.5
X_MIN, X_MAX = -50.0, 100.0
LENGTH, TWO_PI = X_MAX - X_MIN, 2.0 * np.pi
SURVIVAL_TOL = 1e-6
T_EVAL = np.linspace(0.0, 8000.0, 8001)
PEER_BUDGET = 120.0
LARGE_BUDGET = 180.0
T_NEEDED = 6600.0  # S(t) ~ exp(-t/474) drops below 1e-6 near t = 6550


def velocity(phi):
    return V0 * np.cos(phi) + B * V0**2 * np.cos(phi) ** 2


def abp_model(d_x: float = 0.0) -> fpe.DriftDiffusionModel:
    def diffusion(x, phi):
        return {(0, 0): d_x, (1, 1): D_R} if d_x > 0 else {(1, 1): D_R}

    return fpe.DriftDiffusionModel(("x", "phi"), drift=lambda x, phi: (velocity(phi), 0.0),
                                   diffusion=diffusion, name="abp-benchmark",
                                   parameters={"v0": V0, "D_R": D_R, "b": B, "D_x": d_x})


def abp_generator(nx: int, nphi: int, d_x: float = 0.0) -> fpe.Generator:
    grid = fpe.Grid((uniform_axis("x", X_MIN, X_MAX, nx),
                     uniform_axis("phi", 0.0, TWO_PI, nphi, periodic=True)))
    return fpe.assemble_generator(grid, abp_model(d_x),
                                  {"x": (fpe.Reflecting(), fpe.Absorbing("target"))})


def fpe_mfpt(nx: int, nphi: int) -> tuple[float, float]:
    start = time.perf_counter()
    res = fpe.mean_first_passage_time(abp_generator(nx, nphi), {"x": 0.0}, moments=1,
                                      wall_diagnostics=False)
    return res.value, time.perf_counter() - start


def fpe_density(nx: int, nphi: int, rtol: float = 1e-4):
    start = time.perf_counter()
    dist = fpe.arrival_time_distribution(abp_generator(nx, nphi), {"x": 0.0}, t_eval=T_EVAL,
                                         survival_tol=SURVIVAL_TOL, rtol=rtol)
    return dist, time.perf_counter() - start


def rel(value: float, ref: float) -> float:
    return (value - ref) / ref


def l1_error(t: np.ndarray, density: np.ndarray, ref_density: np.ndarray) -> float:
    """integral |f - f_ref| dt on T_EVAL, f given at times t (linear interpolation, 0 outside)."""
    f = np.interp(T_EVAL, t, density, left=0.0, right=0.0)
    return float(np.trapezoid(np.abs(f - ref_density), T_EVAL))


def survival_observables(t: np.ndarray, s: np.ndarray):
    """MFPT (trapezoid + exponential tail) and the step-averaged density -dS/dt at midpoints."""
    t, s = np.asarray(t), np.asarray(s)
    mfpt = float(np.trapezoid(s, t))
    if s[-1] > 0 and s[-2] > s[-1]:
        mfpt += s[-1] * (t[-1] - t[-2]) / np.log(s[-2] / s[-1])
    mid = 0.5 * (t[1:] + t[:-1])
    return mfpt, np.concatenate([[0.0], mid]), np.concatenate([[0.0], -np.diff(s) / np.diff(t)])


# --------------------------------------------------------------------------- fpe itself

def reference(quick: bool) -> dict:
    """Converged MFPT: first-order Richardson in x at two phi resolutions, then order 2 in phi."""
    nxs, nphis = ((600, 1200, 2400), (32, 64)) if quick else ((1200, 2400, 4800), (64, 128))
    start = time.perf_counter()
    table = {(nx, nphi): fpe_mfpt(nx, nphi)[0] for nphi in nphis for nx in nxs}
    x_extrap = {nphi: 2 * table[(nxs[2], nphi)] - table[(nxs[1], nphi)] for nphi in nphis}
    value = x_extrap[nphis[1]] + (x_extrap[nphis[1]] - x_extrap[nphis[0]]) / 3.0
    # Aitken with the observed x order, as an uncertainty estimate of the extrapolation
    d1 = table[(nxs[1], nphis[1])] - table[(nxs[0], nphis[1])]
    d2 = table[(nxs[2], nphis[1])] - table[(nxs[1], nphis[1])]
    order = np.log2(d1 / d2)
    aitken = table[(nxs[2], nphis[1])] + d2 / (2**order - 1)
    return {"value": value, "table": table, "x_extrap": x_extrap, "order": order,
            "uncertainty": abs(aitken - x_extrap[nphis[1]]), "seconds": time.perf_counter() - start}


def reference_density(quick: bool) -> tuple[np.ndarray, dict]:
    """Converged f(t): first-order Richardson in x of two tight-tolerance forward runs."""
    coarse, fine = ((300, 32), (600, 32)) if quick else ((600, 32), (1200, 32))
    start = time.perf_counter()
    f_c = fpe_density(*coarse, rtol=1e-6)[0]
    f_f = fpe_density(*fine, rtol=1e-6)[0]
    ref = 2 * f_f.density - f_c.density
    l1_fine = float(np.trapezoid(np.abs(f_f.density - ref), T_EVAL))
    info = {"grids": (coarse, fine), "l1_fine": l1_fine,
            "mass": float(np.trapezoid(ref, T_EVAL)), "seconds": time.perf_counter() - start}
    return ref, info


def whole_process_seconds(nx: int, nphi: int, repeats: int = 3) -> tuple[list[float], float]:
    code = (
        "import numpy as np, fpe\n"
        "from fpe.engine.grid import uniform_axis\n"
        f"m = fpe.DriftDiffusionModel(('x', 'phi'), drift=lambda x, p: ({V0}*np.cos(p)"
        f" + {B * V0**2}*np.cos(p)**2, 0.0), diffusion=lambda x, p: {{(1, 1): {D_R!r}}})\n"
        f"g = fpe.Grid((uniform_axis('x', {X_MIN}, {X_MAX}, {nx}),"
        f" uniform_axis('phi', 0, 2*np.pi, {nphi}, periodic=True)))\n"
        "gen = fpe.assemble_generator(g, m, {'x': (fpe.Reflecting(), fpe.Absorbing('target'))})\n"
        "print(fpe.mean_first_passage_time(gen, {'x': 0.0}).value)\n"
    )
    times, value = [], float("nan")
    for _ in range(repeats):
        start = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True)
        times.append(time.perf_counter() - start)
        value = float(out.stdout.split()[-1])
    return times, value


def large_attempt(nx: int, ny: int, nphi: int, method: str, options: dict) -> dict:
    """One adjoint MFPT solve of the (x, y, phi) problem; run in a child process by large_case."""
    model = fpe.DriftDiffusionModel(
        ("x", "y", "phi"), drift=lambda x, y, phi: (velocity(phi), V0 * np.sin(phi) - 0.1 * y, 0.0),
        diffusion=lambda x, y, phi: {(1, 1): 0.01, (2, 2): D_R}, name="abp-3axis")
    grid = fpe.Grid((uniform_axis("x", X_MIN, X_MAX, nx), uniform_axis("y", -30.0, 30.0, ny),
                     uniform_axis("phi", 0.0, TWO_PI, nphi, periodic=True)))
    start = time.perf_counter()
    gen = fpe.assemble_generator(grid, model, {"x": (fpe.Reflecting(), fpe.Absorbing("target")),
                                               "y": fpe.Reflecting()})
    out = {"assembly": time.perf_counter() - start, "nnz": int(gen.matrix.nnz)}
    try:
        res = fpe.mean_first_passage_time(gen, {"x": 0.0, "y": 0.0}, method=method, moments=1,
                                          wall_diagnostics=False, rtol=1e-8, **options)
        d = res.diagnostics
        out.update(value=res.value, residual=res.residual, ilu=d["factor_seconds"],
                   iterations=d["iterations"], ilu_nnz=d.get("ilu_nnz", 0))
    except fpe.engine.errors.ConvergenceError as exc:
        out["error"] = str(exc)
    out["seconds"] = time.perf_counter() - start
    out["peak_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    return out


def large_case(nx: int = 160, ny: int = 50, nphi: int = 128) -> None:
    """~1e6-cell (x, y, phi) adjoint MFPT by AMG-GMRES (and ILU-GMRES for comparison), each in a child process."""
    print(f"\n== --large: 3-axis (x, y, phi) grid {nx}x{ny}x{nphi} = {nx * ny * nphi:,} cells, "
          f"adjoint MFPT, rtol 1e-8, each attempt killed after {LARGE_BUDGET:.0f} s")
    attempts = (("amg", {}), ("iterative", {}), ("iterative", {"drop_tol": 1e-6, "fill_factor": 30}))
    here = os.path.dirname(os.path.abspath(__file__))
    for method, options in attempts:
        code = (f"import json, sys; sys.path.insert(0, {here!r}); import bench_engine as b; "
                f"print(json.dumps(b.large_attempt({nx}, {ny}, {nphi}, {method!r}, {options!r})))")
        label = f"method={method!r} {options or '(defaults drop_tol=1e-5, fill_factor=20)'}"
        start = time.perf_counter()
        try:
            out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                 timeout=LARGE_BUDGET)
        except subprocess.TimeoutExpired:
            print(f"  {label}: no result, killed after {time.perf_counter() - start:.0f} s")
            continue
        if out.returncode != 0:
            print(f"  {label}: crashed: {out.stderr.strip().splitlines()[-1:]}")
            continue
        r = json.loads(out.stdout.splitlines()[-1])
        if "error" in r:
            print(f"  {label}: FAILED after {r['seconds']:.1f} s, peak RSS {r['peak_gb']:.2f} GB: "
                  f"{r['error']}")
            continue
        two_axis = fpe_mfpt(nx, nphi)[0]
        print(f"  {label}: total {r['seconds']:.1f} s (assembly {r['assembly']:.1f} s, preconditioner "
              f"{r['ilu']:.1f} s, iterations {r['iterations']}), peak RSS {r['peak_gb']:.2f} GB, "
              f"relative residual {r['residual']:.1e}; ILU nnz {r['ilu_nnz']:,} (Q nnz "
              f"{r['nnz']:,})")
        print(f"    MFPT 3-axis {r['value']:.6f} vs 2-axis {nx}x{nphi} {two_axis:.6f} "
              f"(rel. diff {rel(r['value'], two_axis):.1e}); targets: <= 60 s, <= 8 GB, <= 1e-8")
        return


# --------------------------------------------------------------------------- peers

def fipy_mesh(nx: int, nphi: int):
    from fipy import FaceVariable, PeriodicGrid2DTopBottom

    mesh = PeriodicGrid2DTopBottom(dx=LENGTH / nx, dy=TWO_PI / nphi, nx=nx, ny=nphi)
    mesh = mesh + np.array([[X_MIN], [0.0]])
    faces = np.asarray(mesh.faceCenters)
    u = FaceVariable(mesh=mesh, rank=1, value=np.array([velocity(faces[1]), 0.0 * faces[1]]))
    d_face = FaceVariable(mesh=mesh, value=D_R * np.abs(np.asarray(mesh.faceNormals)[1]))
    start_cells = np.abs(np.asarray(mesh.cellCenters)[0]) < LENGTH / nx
    return mesh, u, d_face, start_cells


def fipy_forward(nx: int, nphi: int, dt: float) -> dict:
    """Default ConvectionTerm (power law = upwind at D_x = 0), implicit Euler, p = 0 on x = 100."""
    from fipy import CellVariable, ConvectionTerm, DiffusionTerm, TransientTerm

    start = time.perf_counter()
    mesh, u, d_face, start_cells = fipy_mesh(nx, nphi)
    vol = np.asarray(mesh.cellVolumes)
    p = CellVariable(mesh=mesh, value=np.where(start_cells, 1.0, 0.0) / vol / start_cells.sum())
    p.constrain(0.0, mesh.facesRight)
    eq = TransientTerm() + ConvectionTerm(coeff=u) == DiffusionTerm(coeff=d_face)
    t, s = [0.0], [1.0]
    while s[-1] > SURVIVAL_TOL and t[-1] < 2 * T_NEEDED:
        eq.solve(var=p, dt=dt)
        t.append(t[-1] + dt)
        s.append(float(np.dot(np.asarray(p.value), vol)))
        elapsed = time.perf_counter() - start
        estimate = elapsed / (len(t) - 1) * T_NEEDED / dt
        if len(t) == 6 and estimate > PEER_BUDGET:
            return {"skipped": f"estimated {estimate:.0f} s > {PEER_BUDGET:.0f} s"}
    seconds = time.perf_counter() - start
    raw, tm, f = survival_observables(t, s)
    return {"seconds": seconds, "mfpt_raw": raw, "mfpt": raw - dt / 2, "t": tm, "density": f,
            "steps": len(t) - 1, "s_max": max(s)}


def fipy_backward(nx: int, nphi: int) -> dict:
    """Steady backward equation written by the user: u.grad T + D_R T_phiphi = -1."""
    from fipy import CellVariable, ConvectionTerm, DiffusionTerm

    start = time.perf_counter()
    mesh, u, d_face, start_cells = fipy_mesh(nx, nphi)
    t_field = CellVariable(mesh=mesh, value=0.0)
    t_field.constrain(0.0, mesh.facesRight)
    t_field.faceGrad.constrain(0.0 * mesh.faceNormals, where=mesh.facesLeft)
    (ConvectionTerm(coeff=-u) == DiffusionTerm(coeff=d_face) + 1.0).solve(var=t_field)
    return {"seconds": time.perf_counter() - start,
            "mfpt": float(np.asarray(t_field.value)[start_cells].mean())}


def pypde_forward(nx: int, nphi: int, dt: float) -> dict:
    """Hand-built upwind split with explicit Euler (py-pde has no upwind flux operator)."""
    from pde import PDE, CallbackTracker, CartesianGrid, ScalarField

    start = time.perf_counter()
    dx = LENGTH / nx
    grid = CartesianGrid([[X_MIN, X_MAX], [0.0, TWO_PI]], [nx, nphi], periodic=[False, True])
    x, phi = grid.cell_coords[..., 0], grid.cell_coords[..., 1]
    v = velocity(phi)
    wall = np.where(x < X_MIN + dx, 1.0 / dx, 0.0)
    consts = {"vp": ScalarField(grid, np.maximum(v, 0.0)),
              "vm": ScalarField(grid, np.minimum(v, 0.0)), "w0": ScalarField(grid, wall), "Dr": D_R}
    eq = PDE({"p": "-d_dx_backward(vp*p) - d_dx_forward(vm*p) - vm*p*w0 + Dr*d2_dy2(p)"},
             bc={"x": {"virtual_point": 0}, "y": "periodic"}, consts=consts)
    start_cells = np.abs(x) < dx
    density0 = np.where(start_cells, 1.0, 0.0) / (dx * TWO_PI / nphi) / start_cells.sum()
    state = ScalarField(grid, density0)
    t, s = [], []

    def record(field, time_):
        t.append(time_)
        s.append(field.integral)
        if s[-1] < SURVIVAL_TOL:
            raise StopIteration

    eq.solve(state.copy(), t_range=dt, dt=dt, tracker=None, backend="numba", adaptive=False)
    compiled = time.perf_counter() - start
    eq.solve(state, t_range=2 * T_NEEDED, dt=dt, tracker=[CallbackTracker(record, interrupts=5.0)],
             backend="numba", adaptive=False)
    seconds = time.perf_counter() - start
    raw, tm, f = survival_observables(t, s)
    return {"seconds": seconds, "compile": compiled, "mfpt_raw": raw, "mfpt": raw + dt / 2,
            "t": tm, "density": f, "s_max": max(s)}


def fplanck_case(nx: int, nphi: int, d_x: float, propagate: bool) -> dict:
    """fplanck with k_B T = 1, drag = 1/D; absorbing wall added to master_matrix by hand."""
    import scipy.sparse.linalg as spla
    from fplanck.solver import FokkerPlanck
    from fplanck.utility import Boundary
    from scipy import constants

    start = time.perf_counter()
    dx = LENGTH / nx
    drag_x = np.inf if d_x == 0 else 1.0 / d_x
    with np.errstate(all="ignore"):
        fp = FokkerPlanck(temperature=1.0 / constants.k, drag=[drag_x, 1.0 / D_R],
                          extent=[LENGTH, TWO_PI], resolution=[dx, TWO_PI / nphi],
                          force=lambda x, phi: np.array([drag_x * velocity(phi + np.pi),
                                                         0.0 * phi]),
                          boundary=[Boundary.REFLECTING, Boundary.PERIODIC])
        exit_rate = (d_x / dx**2 * np.exp(np.clip(velocity(fp.axes[1] + np.pi) * dx / (2 * d_x),
                                                  -100, 100)) if d_x > 0 else np.zeros(nphi))
    last = (nx - 1) * nphi + np.arange(nphi)
    matrix = fp.master_matrix.tolil()
    matrix[last, last] = matrix[last, last].toarray().ravel() - exit_rate
    fp.master_matrix = matrix.tocsc()
    built = time.perf_counter() - start
    start_mask = np.abs(fp.grid[0] + X_MIN + LENGTH / 2) < dx
    p0 = (start_mask / start_mask.sum()).ravel()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        field = spla.spsolve(fp.master_matrix.T.tocsc(), -np.ones(nx * nphi))
    out = {"build": built, "seconds": time.perf_counter() - start, "mfpt": float(p0 @ field),
           "warnings": sorted({str(w.message) for w in caught}),
           "max_rate": float(np.abs(fp.master_matrix.diagonal()).max())}
    if propagate:
        t0 = time.perf_counter()
        times, pt = fp.propagate_interval(lambda x, phi: 1.0 * start_mask, T_NEEDED,
                                          Nsteps=int(T_NEEDED / 5) + 1)
        surv = pt.reshape(len(times), -1).sum(axis=1)
        out["mfpt_time"], out["t"], out["density"] = survival_observables(times, surv)
        out["propagate"] = time.perf_counter() - t0
    return out


def guarded(module: str):
    try:
        __import__(module)
    except ImportError:
        return False
    return True


# --------------------------------------------------------------------------- main

def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="cheaper references, fewer peer cases")
    parser.add_argument("--large", action="store_true", help="also run the ~1e6-cell 3-axis case")
    parser.add_argument("--peers", default="fipy,pypde,fplanck",
                        help="comma list of fipy, pypde, fplanck (or 'none')")
    args = parser.parse_args()
    peers = {p for p in args.peers.split(",") if p and p != "none"}
    if args.large:
        large_case()
    fpe_mfpt(150, 16)  # warm-up: lazy imports

    print("\n== reference (fpe, fine grids + Richardson)")
    ref = reference(args.quick)
    for (nx, nphi), value in ref["table"].items():
        print(f"  {nx:5d}x{nphi:<4d} MFPT {value:.5f}")
    print(f"  x-Richardson per nphi: { {k: round(v, 5) for k, v in ref['x_extrap'].items()} }, "
          f"observed x order {ref['order']:.2f}")
    t_ref = ref["value"]
    print(f"  converged MFPT = {t_ref:.4f} (extrapolation uncertainty ~{ref['uncertainty']:.3f}; "
          f"guide: 479.09) [{ref['seconds']:.1f} s]")
    f_ref, f_info = reference_density(args.quick)
    print(f"  reference density: Richardson of {f_info['grids']} at rtol 1e-6; integral "
          f"{f_info['mass']:.6f}; L1 distance of the finer run {f_info['l1_fine']:.4f} "
          f"[{f_info['seconds']:.1f} s]")

    print("\n== fpe: adjoint MFPT (assembly + one sparse LU solve)")
    ladder = [(150, 16), (300, 16), (150, 32), (300, 32), (600, 32), (600, 64), (1200, 64)]
    ours_mfpt = []
    for nx, nphi in ladder:
        value, seconds = min((fpe_mfpt(nx, nphi) for _ in range(3)), key=lambda r: r[1])
        ours_mfpt.append((nx, nphi, seconds, abs(rel(value, t_ref))))
        print(f"  {nx:5d}x{nphi:<4d} {seconds:8.4f} s  MFPT {value:.4f}  "
              f"err {rel(value, t_ref):+.3%}")
    nx0, nphi0 = next((nx, nphi) for nx, nphi, _, e in ours_mfpt if e <= 1e-3)
    times, value = whole_process_seconds(nx0, nphi0)
    print(f"  smallest grid with |err| <= 0.1 %: {nx0}x{nphi0}; whole process "
          f"(python -c, imports included): {min(times):.2f}-{max(times):.2f} s over "
          f"{len(times)} runs "
          f"(target <= 1 s), MFPT {value:.4f}")

    print("\n== fpe: arrival-time density (adaptive BDF2, rtol 1e-4, until S < 1e-6)")
    ours_density = []
    for nx, nphi in [(150, 16), (300, 16), (150, 32), (300, 32), (600, 32)]:
        dist, seconds = fpe_density(nx, nphi)
        d = dist.diagnostics
        err = l1_error(dist.t, dist.density, f_ref)
        ours_density.append((nx, nphi, seconds, err, abs(rel(dist.mean, t_ref))))
        print(f"  {nx:5d}x{nphi:<4d} {seconds:7.3f} s  L1 {err:.4f}  mean {dist.mean:.4f} "
              f"(err {rel(dist.mean, t_ref):+.3%})  S_end {dist.survival_end:.1e}  mass balance "
              f"{dist.mass_balance:.1e}  steps {d['steps']} rejected {d['rejected']} "
              f"factorisations {d['factorisations']} ({d['factor_seconds']:.2f} s)")

    peer_rows = []  # (label, quantity, seconds, error)
    print("\n== peers (BLAS/numba threads = 1; each run bounded to ~"
          f"{PEER_BUDGET:.0f} s by estimate)")
    if "fipy" in peers:
        print("  FiPy", "" if guarded("fipy") else "not installed")
    if "fipy" in peers and guarded("fipy"):
        for nx, nphi in [(150, 32), (300, 32), (600, 64)]:
            r = fipy_backward(nx, nphi)
            same = fpe_mfpt(nx, nphi)[0]
            peer_rows.append((f"FiPy steady backward {nx}x{nphi}", "mfpt", r["seconds"],
                              abs(rel(r["mfpt"], t_ref))))
            print(f"    steady backward (user-written adjoint) {nx}x{nphi}: {r['seconds']:.2f} s  "
                  f"MFPT {r['mfpt']:.4f} err {rel(r['mfpt'], t_ref):+.3%}  (fpe same grid "
                  f"{same:.4f})")
        cases = [(150, 32, 10.0)] if args.quick else [(150, 32, 5.0), (300, 32, 5.0)]
        for nx, nphi, dt in cases:
            r = fipy_forward(nx, nphi, dt)
            if "skipped" in r:
                print(f"    transient {nx}x{nphi} dt={dt}: skipped, {r['skipped']}")
                continue
            err_f = l1_error(r["t"], r["density"], f_ref)
            label = f"FiPy transient {nx}x{nphi} dt={dt:g}"
            peer_rows += [(label, "mfpt", r["seconds"], abs(rel(r["mfpt"], t_ref))),
                          (label, "density", r["seconds"], err_f)]
            print(f"    transient implicit Euler {nx}x{nphi} dt={dt:g}: {r['seconds']:.1f} s "
                  f"({r['steps']} steps)  MFPT raw {r['mfpt_raw']:.4f} (err "
                  f"{rel(r['mfpt_raw'], t_ref):+.3%}), -dt/2 {r['mfpt']:.4f} (err "
                  f"{rel(r['mfpt'], t_ref):+.3%})  density L1 {err_f:.4f}  S_max {r['s_max']:.6f}")
        print("    cannot: no first-passage observables (S, f, MFPT summed by hand); the backward "
              "equation and its reflecting-wall condition T.faceGrad = 0 must be written by hand; "
              "re-factorises every time step")
    if "pypde" in peers:
        print("  py-pde", "" if guarded("pde") else "not installed")
    if "pypde" in peers and guarded("pde"):
        nx, nphi, dt = 150, 32, 0.25
        r = pypde_forward(nx, nphi, dt)
        err_f = l1_error(r["t"], r["density"], f_ref)
        label = f"py-pde explicit Euler {nx}x{nphi} dt={dt:g}"
        peer_rows += [(label, "mfpt", r["seconds"], abs(rel(r["mfpt"], t_ref))),
                      (label, "density", r["seconds"], err_f)]
        print(f"    hand-built upwind, explicit Euler {nx}x{nphi} dt={dt:g}: {r['seconds']:.1f} s "
              f"(of which compile + first step {r['compile']:.1f} s)  MFPT raw "
              f"{r['mfpt_raw']:.4f}, +dt/2 {r['mfpt']:.4f} (err {rel(r['mfpt'], t_ref):+.3%})  "
              f"density L1 {err_f:.4f}  S_max {r['s_max']:.6f}")
        print("    cannot: no upwind flux operator or absorbing flux BC (d_dx with value 0 blocks "
              "the outflow); no implicit sparse stepper (dt is explicit-limited); no adjoint solve")
    if "fplanck" in peers:
        print("  fplanck", "" if guarded("fplanck") else
              "not installed (fplanck >= 1.0 needs Python >= 3.12; 0.2.2 fails with numpy 2)")
    if "fplanck" in peers and guarded("fplanck"):
        r = fplanck_case(150, 32, 0.0, propagate=False)
        print(f"    D_x = 0 (as posed) 150x32: build {r['build']:.2f} s, no error or warning from "
              f"fplanck; adjoint of the hacked master matrix: MFPT {r['mfpt']:.3e}, scipy says "
              f"{r['warnings']} (D_x = 0 leaves no x transport at all)")
        r = fplanck_case(150, 32, 1.0, propagate=True)
        sg = fpe.mean_first_passage_time(abp_generator(1200, 64, d_x=1.0), {"x": 0.0}).value
        err_f = l1_error(r["t"], r["density"], f_ref)
        label = "fplanck D_x=1 150x32 expm_multiply"
        peer_rows += [(label, "mfpt", r["build"] + r["propagate"], abs(rel(r["mfpt_time"], t_ref))),
                      (label, "density", r["build"] + r["propagate"], err_f)]
        print(f"    D_x = 1 150x32: build {r['build']:.2f} s, propagate_interval "
              f"{r['propagate']:.1f} s, MFPT adjoint {r['mfpt']:.3f} / time {r['mfpt_time']:.3f} "
              f"(err {rel(r['mfpt_time'], t_ref):+.2%}; same physics D_x=1 by fpe SG 1200x64: "
              f"{sg:.3f})  density L1 {err_f:.4f}  max rate {r['max_rate']:.2f}")
        print("    cannot: D = 0 on any axis; absorbing boundaries (Boundary has only REFLECTING "
              "and PERIODIC); first-passage observables; its drift is v sinh(Pe/2)/(Pe/2)")

    print("\n== ratios: peer time / fpe time at equal or better accuracy")
    print(f"  {'peer run':42s} {'quantity':8s} {'peer s':>8s} {'error':>9s}   "
          "fpe grid   fpe s   ratio")
    for label, quantity, seconds, err in peer_rows:
        if quantity == "mfpt":
            ok = [(s, f"{nx}x{nphi}") for nx, nphi, s, e in ours_mfpt if e <= err]
        else:
            ok = [(s, f"{nx}x{nphi}") for nx, nphi, s, e, _ in ours_density if e <= err]
        err_text = f"{err:.3%}" if quantity == "mfpt" else f"L1 {err:.4f}"
        if not ok:
            print(f"  {label:42s} {quantity:8s} {seconds:8.2f} {err_text:>9s}   (no fpe run in the "
                  "ladder is as accurate)")
            continue
        best, grid = min(ok)
        print(f"  {label:42s} {quantity:8s} {seconds:8.2f} {err_text:>9s}   {grid:9s} {best:7.4f} "
              f"{seconds / best:7.0f}x")


def pin_threads() -> None:
    """Re-run this script with single-threaded BLAS/OpenMP/numba unless already pinned."""
    if any(os.environ.get(v) != "1" for v in THREAD_VARS):
        os.environ.update(dict.fromkeys(THREAD_VARS, "1"))
        os.execv(sys.executable, [sys.executable, *sys.argv])


if __name__ == "__main__":
    pin_threads()
    main()
