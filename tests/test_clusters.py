"""Periodic 4-neighbour cluster labelling against a plain breadth-first search."""
import numpy as np
import pytest

import reference
from sim import label_clusters


@pytest.mark.parametrize("p", [0.1, 0.4, 0.593, 0.8])
@pytest.mark.parametrize("shape", [(2, 2), (3, 7), (16, 16), (33, 33)])
def test_random_masks_match_bfs(shape, p):
    rng = np.random.default_rng(int(p * 1000) + shape[0])
    for _ in range(5):
        broken = rng.random(shape) < p
        labels, sizes = label_clusters(broken)
        assert sorted(sizes.tolist(), reverse=True) == reference.bfs_clusters(broken)
        assert np.all((labels >= 0) == broken)
        # Labels agree with the sizes they claim, and neighbours share a label.
        np.testing.assert_array_equal(np.bincount(labels[broken], minlength=len(sizes)), sizes)
        for axis in (0, 1):
            nb = np.roll(labels, -1, axis=axis)
            both = broken & np.roll(broken, -1, axis=axis)
            assert np.all(labels[both] == nb[both])


def test_wrapping_clusters():
    L = 8
    stripe = np.zeros((L, L), dtype=bool)
    stripe[3, :] = True                      # a row wrapping around x
    assert label_clusters(stripe)[1].tolist() == [L]
    corners = np.zeros((L, L), dtype=bool)
    corners[0, 0] = corners[0, L - 1] = corners[L - 1, 0] = corners[L - 1, L - 1] = True
    assert label_clusters(corners)[1].tolist() == [4]   # one cluster across both seams
    diagonal = np.eye(L, dtype=bool)         # diagonal neighbours are not connected
    assert label_clusters(diagonal)[1].tolist() == [1] * L
    assert label_clusters(np.zeros((L, L), dtype=bool))[1].tolist() == []
    assert label_clusters(np.ones((L, L), dtype=bool))[1].tolist() == [L * L]


def test_rejects_non_2d():
    with pytest.raises(ValueError, match="2-D"):
        label_clusters(np.zeros(9, dtype=bool))
