"""fts_mj.borrow.borrowed: a view of the same memory, shape and strides, that counts no reference."""
from __future__ import annotations

import numpy as np

from fts_mj.borrow import borrowed
from fts_mj.jitcache import njit


@njit
def _write_through(a, i, k):
    v = borrowed(a[0, i, :, :k])  # a strided view, as a plug-in law's inbox payload is
    for d in range(v.shape[0]):
        for f in range(v.shape[1]):
            for c in range(v.shape[2]):
                v[d, f, c] = 100.0 * d + 10.0 * f + c
    return v.shape, v.strides, v.ctypes.data


def test_a_borrowed_view_is_the_same_memory_shape_and_strides():
    a = np.zeros((2, 4, 3, 5, 2))
    shape, strides, address = _write_through(a, 2, 3)
    view = a[0, 2, :, :3]
    assert shape == view.shape and strides == view.strides
    assert address == view.ctypes.data
    expect = np.zeros_like(a)
    d, f, c = np.meshgrid(range(3), range(3), range(2), indexing="ij")
    expect[0, 2, :, :3] = 100.0 * d + 10.0 * f + c
    np.testing.assert_array_equal(a, expect)  # written there and nowhere else


def test_borrowed_takes_arrays_only():
    import pytest
    from numba.core.errors import TypingError

    @njit
    def bad(x):
        return borrowed(x)

    with pytest.raises(TypingError):
        bad(1.0)
