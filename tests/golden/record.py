"""Record the golden JSON outputs of the CLI cases in ``cases.py`` (run from the repository root)."""

import contextlib
import io
import json
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from cases import CASES, SLOW_CASES, SWEEP_ARGV, SWEEP_COLUMNS, SWEEP_TOML  # noqa: E402

from fpe.app.cli import main  # noqa: E402


def run_case(argv: list[str]) -> dict:
    """Run ``fpe <argv> --json`` in this process and return the parsed JSON."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main([*argv, "--json"])
    if code != 0:
        raise RuntimeError(f"fpe {' '.join(argv)} exited {code}")
    return json.loads(buf.getvalue())


def run_sweep_case(tmp: pathlib.Path) -> list[dict]:
    """Run the sweep case in ``tmp`` and return the golden columns of its CSV rows."""
    import csv

    config = tmp / "sweep.toml"
    config.write_text(SWEEP_TOML)
    run_case([*SWEEP_ARGV, "--config", str(config), "--out", str(tmp / "out")])
    with open(tmp / "out" / "sweep.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [{k: float(row[k]) for k in SWEEP_COLUMNS} for row in rows]


if __name__ == "__main__":
    import tempfile

    only = set(sys.argv[1:])
    with tempfile.TemporaryDirectory() as tmp:
        if not only or "sweep" in only:
            rows = run_sweep_case(pathlib.Path(tmp))
            (HERE / "sweep.json").write_text(json.dumps(rows, indent=1, sort_keys=True) + "\n")
            print("sweep recorded")
    for name, argv in CASES + SLOW_CASES:
        if only and name not in only:
            continue
        out = run_case(argv)
        (HERE / f"{name}.json").write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
        print(name, "recorded")
