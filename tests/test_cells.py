"""`common.cells.nonzero_rc`: ``np.nonzero`` of a 2-D mask, the same arrays in the same order."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from common.cells import nonzero_rc


@settings(max_examples=200, deadline=None)
@given(
    mask=hnp.arrays(bool, hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=40)),
    step_r=st.integers(1, 3),
    step_c=st.integers(-3, 3).filter(bool),
    fortran=st.booleans(),
)
def test_nonzero_rc_equals_numpy_nonzero(mask, step_r, step_c, fortran):
    for m in (mask, mask[::step_r, ::step_c], np.asfortranarray(mask) if fortran else mask.T):
        r, c = nonzero_rc(m)
        er, ec = np.nonzero(m)
        assert r.dtype == er.dtype and c.dtype == ec.dtype
        np.testing.assert_array_equal(r, er)
        np.testing.assert_array_equal(c, ec)


def test_known_answer_and_empty_shapes():
    m = np.zeros((3, 4), dtype=bool)
    m[0, 3] = m[2, 0] = m[2, 2] = True
    r, c = nonzero_rc(m)
    assert r.tolist() == [0, 2, 2] and c.tolist() == [3, 0, 2]
    for shape in ((0, 5), (5, 0), (0, 0)):
        r, c = nonzero_rc(np.zeros(shape, dtype=bool))
        assert r.size == c.size == 0
