"""The environment's rollouts, the heuristics' episodes and the planner's plan are those of the
stored fingerprints (``tests/_golden.py``): a refactoring that changes behaviour fails here."""

from __future__ import annotations

import numpy as np
import pytest

from _golden import GOLDEN, compute


@pytest.fixture(scope="module")
def stored():
    with np.load(GOLDEN) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def now():
    return compute()


def test_every_fingerprint_is_reproduced(stored, now):
    assert set(now) == set(stored)
    for key in sorted(stored):
        a, b = now[key], stored[key]
        assert a.shape == b.shape, key
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9, err_msg=key)


def test_fingerprints_are_not_trivial(stored):
    # the rollouts move, earn rewards of both signs somewhere, and the plan flies
    assert np.ptp(stored["paper_s0_rew"]) > 0
    assert np.ptp(stored["short_plan_pos"][:, :, 0]) > 100.0
    assert stored["line_ret"][0] != stored["hover_ret"][0]
