"""Union-find components and the pixel grid's edges against scipy and by hand."""

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.csgraph

from pipeline.numerics.graph import components, grid_edges


@pytest.mark.parametrize("seed", range(5))
def test_union_find_components_match_scipy(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    e = int(rng.integers(0, 2 * n))
    src, dst = rng.integers(0, n, e), rng.integers(0, n, e)  # self loops and repeats included
    count, labels = components(src, dst, n)
    graph = scipy.sparse.coo_matrix((np.ones(e, np.int8), (src, dst)), shape=(n, n))
    want_count, want = scipy.sparse.csgraph.connected_components(graph, directed=False)
    assert count == want_count and np.array_equal(labels, want)


def test_grid_edges_wrap_the_seam_but_not_the_poles():
    p, q, vertical = grid_edges(2, 3)
    edges = set(zip(p.tolist(), q.tolist()))
    assert edges == {(0, 1), (1, 2), (2, 0), (3, 4), (4, 5), (5, 3), (0, 3), (1, 4), (2, 5)}
    assert int(vertical.sum()) == 3 and not p.flags.writeable
