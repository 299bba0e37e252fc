import numpy as np
import pytest

from digitize.mapping import _first_of_each


@pytest.mark.parametrize("span", [2, 1 << 40, 1 << 62])   # the last does not pack: np.unique
@pytest.mark.parametrize("n", [0, 1, 7, 16_000])
def test_each_keys_first_index_is_numpys(n, span):
    """The rays a frame traces (one per distinct end cell and kind) are those np.unique's
    first occurrences give, in the same order: the same grid."""
    key = np.random.default_rng(n).integers(-span, span, n)
    assert np.array_equal(_first_of_each(key), np.unique(key, return_index=True)[1])
