"""in_parts: the parts a kernel is run over, on any number of threads."""

import numba
import pytest

from sph2vdb.splat.grids import in_parts


@pytest.fixture
def two_threads():
    before = numba.get_num_threads()
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    yield
    numba.set_num_threads(before)


def _record(start, stop, seen):
    seen.append((start, stop))


@pytest.mark.parametrize("threads", [1, 2])
def test_every_part_runs_once_with_bounds_that_do_not_depend_on_the_threads(threads):
    before = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        seen = []
        in_parts(_record, 10, 4, seen)
    finally:
        numba.set_num_threads(before)
    assert sorted(seen) == [(0, 2), (2, 5), (5, 7), (7, 10)]


def test_more_parts_than_items_gives_one_item_a_part(two_threads):
    seen = []
    in_parts(_record, 3, 512, seen)
    assert sorted(seen) == [(0, 1), (1, 2), (2, 3)]


def test_a_kernels_error_reaches_the_caller(two_threads):
    def failing(start, stop):
        if start == 5:
            raise ValueError("part at 5")

    with pytest.raises(ValueError, match="part at 5"):
        in_parts(failing, 10, 4)
