"""Boundary objects and their resolution (error cases: test_validation_errors)."""

import numpy as np
import pytest
from oracles import drift_diffusion_1d

import fpe
from fpe.engine.boundary import Absorbing, Periodic, Reflecting, resolve_boundaries
from fpe.engine.grid import Grid, uniform_axis


def _grid():
    return Grid((uniform_axis("x", 0, 1, 4), uniform_axis("phi", 0, 1, 3, periodic=True)))


def test_defaults_are_reflecting_and_periodic():
    resolved = resolve_boundaries(_grid(), None)
    assert resolved == ((Reflecting(), Reflecting()), (Periodic(), Periodic()))


def test_single_condition_applies_to_both_sides_and_pairs_are_ordered():
    g = _grid()
    assert resolve_boundaries(g, {"x": Absorbing("t")})[0] == (Absorbing("t"), Absorbing("t"))
    assert resolve_boundaries(g, {"x": [Reflecting(), Absorbing("t")]})[0] == (
        Reflecting(),
        Absorbing("t"),
    )


def test_value_semantics():
    assert Absorbing("a") == Absorbing("a") and Absorbing("a") != Absorbing("b")
    assert Absorbing().sink == "target"
    assert hash(Reflecting()) == hash(Reflecting())


def test_reflecting_walls_conserve_and_absorbing_sides_make_sinks():
    g = Grid((uniform_axis("x", 0, 1, 5),))
    model = drift_diffusion_1d(0.3, 0.2)
    closed = fpe.assemble_generator(g, model)
    assert closed.sinks == {}
    col = np.asarray(closed.matrix.sum(axis=0)).ravel()
    # a closed system: every column sums to zero to round-off of the largest rate
    assert np.abs(col).max() <= 1e-14 * np.abs(closed.matrix.diagonal()).max()

    gen = fpe.assemble_generator(g, model, {"x": (Absorbing("left"), Absorbing("right"))})
    assert gen.sink_labels == ("left", "right")
    # only the two boundary cells feed their sinks
    assert np.flatnonzero(gen.sinks["left"]).tolist() == [0]
    assert np.flatnonzero(gen.sinks["right"]).tolist() == [4]


def test_sides_sharing_a_label_add_up():
    g = Grid((uniform_axis("x", 0, 1, 5),))
    model = drift_diffusion_1d(0.0, 1.0)
    both = fpe.assemble_generator(g, model, {"x": Absorbing("out")})
    split = fpe.assemble_generator(g, model, {"x": (Absorbing("a"), Absorbing("b"))})
    assert both.sink_labels == ("out",)
    # same faces, one label: identical rates (exact: same arithmetic)
    np.testing.assert_array_equal(both.sinks["out"], split.sinks["a"] + split.sinks["b"])


@pytest.mark.parametrize("side", [0, 1])
def test_absorbing_face_rate_is_half_cell_diffusion(side):
    # Pure diffusion: the absorbing face sits half a cell from the centre with
    # psi = 0 there, so the exit rate of the boundary cell is D / (h/2) / h.
    n, D = 8, 0.7
    g = Grid((uniform_axis("x", 0, 2, n),))
    bc = (Absorbing("s"), Reflecting()) if side == 0 else (Reflecting(), Absorbing("s"))
    gen = fpe.assemble_generator(g, drift_diffusion_1d(0.0, D), {"x": bc})
    h = 2.0 / n
    cell = 0 if side == 0 else n - 1
    assert gen.sinks["s"][cell] == pytest.approx(2 * D / h**2, rel=1e-14)  # round-off only
