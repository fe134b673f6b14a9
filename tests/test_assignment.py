"""The one assignment solver: gating, forbidden pairs, and optimality against brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from trackfuse.association import linear_assignment


def test_square_optimum() -> None:
    # Greedy would take (0, 0) at cost 1 and leave (1, 1) at cost 10; the optimum crosses.
    cost = np.array([[1.0, 2.0], [2.0, 10.0]])
    matches, un_r, un_c = linear_assignment(cost)
    assert sorted(map(tuple, matches.tolist())) == [(0, 1), (1, 0)]
    assert un_r.size == 0 and un_c.size == 0


def test_threshold_gates_pairs() -> None:
    cost = np.array([[0.2, 0.9], [0.95, 0.99]])
    matches, un_r, un_c = linear_assignment(cost, thresh=0.5)
    assert matches.tolist() == [[0, 0]]
    assert un_r.tolist() == [1] and un_c.tolist() == [1]


@pytest.mark.parametrize("forbid", [np.nan, np.inf])
def test_nan_and_inf_may_not_pair(forbid: float) -> None:
    cost = np.array([[forbid, 0.3], [forbid, forbid]])
    matches, un_r, un_c = linear_assignment(cost)
    assert matches.tolist() == [[0, 1]]
    assert un_r.tolist() == [1] and un_c.tolist() == [0]


@pytest.mark.parametrize("shape", [(0, 0), (0, 3), (4, 0)])
def test_empty(shape: tuple[int, int]) -> None:
    matches, un_r, un_c = linear_assignment(np.zeros(shape))
    assert matches.shape == (0, 2)
    assert un_r.tolist() == list(range(shape[0])) and un_c.tolist() == list(range(shape[1]))


def test_all_forbidden() -> None:
    matches, un_r, un_c = linear_assignment(np.full((2, 3), np.nan))
    assert matches.shape == (0, 2) and un_r.tolist() == [0, 1] and un_c.tolist() == [0, 1, 2]


def test_rejects_non_2d() -> None:
    with pytest.raises(ValueError, match="2-D"):
        linear_assignment(np.zeros(3))


def test_matches_brute_force_on_random_gated_matrices() -> None:
    # Most allowed pairs first, then least cost: checked against enumerating every assignment.
    rng = np.random.default_rng(0)
    for _ in range(200):
        n, m = (int(v) for v in rng.integers(1, 5, size=2))
        cost = rng.random((n, m))
        cost[rng.random((n, m)) < 0.3] = np.nan
        matches, un_r, un_c = linear_assignment(cost, thresh=0.8)
        allowed = np.isfinite(cost) & (cost <= 0.8)
        best = (0, 0.0)
        for perm in itertools.permutations(range(m), min(n, m)):
            pairs = [(i, j) for i, j in zip(range(n), perm) if allowed[i, j]]
            key = (len(pairs), -sum(cost[i, j] for i, j in pairs))
            if key > (best[0], -best[1]):
                best = (len(pairs), -key[1])
        if n > m:  # permutations above fix the rows; cover the transposed case too
            for perm in itertools.permutations(range(n), m):
                pairs = [(i, j) for j, i in enumerate(perm) if allowed[i, j]]
                key = (len(pairs), -sum(cost[i, j] for i, j in pairs))
                if key > (best[0], -best[1]):
                    best = (len(pairs), -key[1])
        assert len(matches) == best[0]
        assert cost[matches[:, 0], matches[:, 1]].sum() == pytest.approx(best[1])
        assert len(un_r) + len(matches) == n and len(un_c) + len(matches) == m
