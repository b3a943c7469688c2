"""Image checks of saa.core.validate: one rule for every stage that takes a frame."""

from __future__ import annotations

import numpy as np
import pytest

from saa.core.validate import as_float32, check_image


@pytest.mark.parametrize("bad,match", [
    (np.zeros((3, 4, 3), np.uint8), "2-D"), (np.zeros(5), "2-D"), (np.zeros((0, 4)), "2-D"),
    (np.array([["a"]]), "real-valued"), (np.zeros((2, 2), complex), "real-valued"),
])
def test_bad_images_raise_naming_the_array(bad, match):
    with pytest.raises(ValueError, match=f"^Y .*{match}"):
        check_image(bad, name="Y")
    with pytest.raises(ValueError, match=match):
        as_float32(bad)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int32, np.float16, np.float64, np.bool_])
def test_as_float32_keeps_values_and_never_touches_the_input(rng, dtype):
    a = (rng.random((7, 9)) * 200).astype(dtype)
    before = a.copy()
    f = as_float32(a)
    assert f.dtype == np.float32 and f.shape == a.shape and f is not a
    np.testing.assert_array_equal(f, a.astype(np.float32))
    np.testing.assert_array_equal(a, before)


def test_float32_and_checked_images_are_not_copied(rng):
    a = rng.random((4, 5), dtype=np.float32)
    assert as_float32(a) is a and check_image(a) is a
    u = np.zeros((3, 3), np.uint8)
    assert check_image(u) is u
