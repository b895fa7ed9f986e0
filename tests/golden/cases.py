"""The fixed CLI inputs whose JSON outputs are kept as golden records.

Each case is ``(name, argv)``; ``argv`` is what follows ``fpe``.  The cases are cheap (coarse grids,
small ensembles, fixed seeds) so that the whole set runs in the fast suite, and they spell out every
setting whose default may legitimately change, so that a golden mismatch means changed numerics.
Record them with ``python tests/golden/record.py`` (from the repository root).
"""

TRAP = ["--beta", "10", "--L", "100", "--x-min", "-100"]

CASES: list[tuple[str, list[str]]] = [
    ("mfpt_trap_linear", ["mfpt", *TRAP, "--closure", "linear", "--resolution", "coarse"]),
    ("mfpt_trap_self_consistent", ["mfpt", *TRAP, "--closure", "self-consistent", "--resolution", "coarse"]),
    ("mfpt_trap_coarse_grained", ["mfpt", *TRAP, "--closure", "coarse-grained", "--resolution", "coarse"]),
    ("mfpt_trap_delayed", ["mfpt", *TRAP, "--closure", "delayed", "--resolution", "coarse"]),
    ("mfpt_trap_3d", ["mfpt", *TRAP, "--closure", "self-consistent", "--rotation", "3d",
                      "--resolution", "coarse"]),
    ("mfpt_trap_noextrap", ["mfpt", *TRAP, "--closure", "self-consistent", "--resolution", "coarse",
                            "--no-extrapolate", "--d-trans", "0.01"]),
    ("mfpt_nudging", ["mfpt", "--model", "photon-nudging", "--alpha0", "30", "--L", "5",
                      "--outer-radius", "40", "--resolution", "coarse"]),
    ("arrival_trap", ["arrival", *TRAP, "--closure", "self-consistent", "--resolution", "coarse"]),
    ("steady_channel", ["steady", "--coords", "y,phi", "--beta", "10", "--resolution", "coarse"]),
    ("mc_delayed", ["mc", "--dynamics", "delayed", "--beta", "10", "--L", "20", "--x-min", "-50",
                    "--n", "200", "--dt", "0.05", "--seed", "1", "--workers", "1", "--backend", "numpy",
                    "--quiet"]),
    ("mc_small_delay", ["mc", "--dynamics", "linear", "--beta", "10", "--L", "20", "--x-min", "-50",
                        "--n", "200", "--dt", "0.05", "--seed", "2", "--workers", "1", "--backend", "numpy",
                        "--quiet"]),
    ("mc_nudging", ["mc", "--model", "photon-nudging", "--alpha0", "30", "--L", "5", "--n", "100",
                    "--dt", "0.05", "--seed", "3", "--workers", "1", "--backend", "numpy", "--quiet",
                    "--t-max", "2000"]),
]

#: Keys whose values are measurements of the machine, not of the physics.
VOLATILE_KEYS = frozenset({"wall_s", "wall_seconds", "seconds", "peak_rss_mb", "version", "backend",
                           "config_hash", "linear_solver"})

#: A sweep case: the TOML table, the extra flags, and the CSV columns kept in the golden record.
SWEEP_TOML = "[sweep]\nbeta = [5, 10]\n"
SWEEP_ARGV = ["sweep", "--L", "100", "--resolution", "coarse", "--closure", "self-consistent",
              "--scheduler", "serial", "--quiet"]
SWEEP_COLUMNS = ("beta", "L", "mfpt", "mfpt_grid", "grid_error_estimate", "std", "paper_formula", "x_min",
                 "d_rot", "tau_r")

#: Slow cases (Monte Carlo ensembles of several models), checked by ``pytest -m slow``.
SLOW_CASES: list[tuple[str, list[str]]] = [
    ("validate_trap", ["validate", "--beta", "10", "--L", "20", "--x-min", "-50", "--n", "100", "--dt", "0.05",
                       "--resolution", "coarse", "--workers", "1", "--quiet"]),
]
