"""docs/_ext/quick_figures.py: the Sphinx extension that builds and embeds the quick figures.

The full path (``fpe figures --quick`` inside a Sphinx build) runs in CI's docs step; these tests
check its pieces quickly: the split over processes, the caption parser, the display width and that
a failing figure process fails the build.  They need Sphinx (the ``docs`` extra).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

pytest.importorskip("sphinx")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "docs" / "_ext"))
import quick_figures
from sphinx.errors import ExtensionError

NAMES = quick_figures._figure_names()


@pytest.mark.parametrize("jobs", [1, 2, 3, 4, 20])
def test_groups_cover_every_figure_once_in_registry_order(jobs: int) -> None:
    groups = quick_figures._groups(NAMES, quick_figures.DEFAULT_COST, jobs)
    assert sorted(n for g in groups for n in g) == sorted(NAMES)
    assert len(groups) == min(jobs, len(NAMES) - 1)  # et and 2et are one unit
    for group in groups:
        assert group == sorted(group, key=NAMES.index)
        assert ("et" in group) == ("2et" in group)  # 2et reads et's checkpoints


def test_groups_balance_the_cost() -> None:
    cost = dict.fromkeys(NAMES, 1.0)
    cost["channel_width"] = 10.0
    groups = quick_figures._groups(NAMES, cost, 2)
    # 10 s against ten 1-s figures: longest-first puts it alone in one process, the rest in the other
    assert ["channel_width"] in groups
    assert sum(len(g) for g in groups) == len(NAMES)


def test_caption_is_the_text_between_title_and_parameters() -> None:
    text = "# fig_3et\n\nMean arrival time\nagainst L.\n\n## Parameters\n\n```json\n{}\n```\n"
    assert quick_figures._caption(text, "3et") == "Mean arrival time against L."
    with pytest.raises(ExtensionError, match="no caption"):
        quick_figures._caption("# fig_3et\n\n## Parameters\n", "3et")


def test_width_from_the_png_header(tmp_path: Path) -> None:
    def png(width: int) -> Path:
        path = tmp_path / f"w{width}.png"
        path.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00\x00\x00\rIHDR" + width.to_bytes(4, "big") + b"\x00" * 8)
        return path

    assert quick_figures._width(png(2100)) == "100%"  # two-column figure at 300 dpi
    assert quick_figures._width(png(1020)) == "60%"  # one-column figure
    (tmp_path / "bad.png").write_bytes(b"GIF89a" + b"\x00" * 30)
    with pytest.raises(ExtensionError, match="not a PNG"):
        quick_figures._width(tmp_path / "bad.png")


def test_a_failing_figure_process_fails_the_build(tmp_path: Path) -> None:
    out = tmp_path / quick_figures.OUT
    out.mkdir(parents=True)
    log = out / "build-0.log"
    log.write_text("Traceback: something broke\n")
    proc = subprocess.Popen([sys.executable, "-c", "import sys; sys.exit(3)"])
    app = SimpleNamespace(srcdir=str(tmp_path), quick_figures_run={
        "key": "k", "names": ["3et"], "runs": [(["3et"], log, proc)], "start": 0.0})
    with pytest.raises(ExtensionError, match=r"exit 3[\s\S]*something broke"):
        quick_figures.finish_quick_figures(app)
    assert not (out / "stamp.json").exists()  # the next build tries again


def test_a_successful_run_writes_the_stamp(tmp_path: Path) -> None:
    out = tmp_path / quick_figures.OUT
    out.mkdir(parents=True)
    for ext in ("png", "md"):
        (out / f"fig_3et.{ext}").write_text("x")
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    app = SimpleNamespace(srcdir=str(tmp_path), quick_figures_run={
        "key": "k", "names": ["3et"], "runs": [(["3et"], out / "build-0.log", proc)], "start": 0.0})
    quick_figures.finish_quick_figures(app)
    assert '"hash": "k"' in (out / "stamp.json").read_text()


def test_a_process_that_exits_0_without_its_figure_fails_the_build(tmp_path: Path) -> None:
    out = tmp_path / quick_figures.OUT
    out.mkdir(parents=True)
    (out / "build-0.log").write_text("")
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    app = SimpleNamespace(srcdir=str(tmp_path), quick_figures_run={
        "key": "k", "names": ["3et"], "runs": [(["3et"], out / "build-0.log", proc)], "start": 0.0})
    with pytest.raises(ExtensionError, match="exit 0"):
        quick_figures.finish_quick_figures(app)


def test_an_up_to_date_cache_is_reused_and_the_lock_released(tmp_path: Path) -> None:
    import fcntl

    out = tmp_path / quick_figures.OUT
    out.mkdir(parents=True)
    for name in NAMES:
        for ext in ("png", "md"):
            (out / f"fig_{name}.{ext}").write_text("x")
    key = quick_figures._source_hash(NAMES)
    (out / "stamp.json").write_text(f'{{"hash": "{key}"}}')
    app = SimpleNamespace(srcdir=str(tmp_path))
    quick_figures.start_quick_figures(app)
    assert app.quick_figures_run is None  # nothing started
    with (out.parent / "figures.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)  # raises BlockingIOError if still held
