"""The batch path agrees with the single-aircraft path."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim_plant.batch import BatchPlantModel, batch_from_trims
from sim_plant.linearise import model_for_trim
from sim_plant.trim import trim


@pytest.fixture(scope="module")
def fleet(params):
    """Five different aircraft: conditions, a climb, a heavier mass, a wind, a stratosphere case."""
    heavy = replace(params, aircraft=replace(params.aircraft, mass_kg=6700.0))
    windy = replace(params, turbulence=replace(params.turbulence, wind_ned_m_s=(10.0, -5.0, 1.0)))
    plist = [params, params, heavy, windy, params]
    trims = [trim(params, 2000.0, tas_m_s=90.0), trim(params, 4000.0, tas_m_s=110.0, roc_m_s=3.0),
             trim(heavy, 3000.0, ias_m_s=100.0), trim(windy, 4000.0, tas_m_s=110.0),
             trim(params, 11500.0, tas_m_s=180.0)]
    return plist, trims


def test_batch_equals_single_to_1e9(fleet):
    plist, trims = fleet
    model, X, U = batch_from_trims(plist, trims)
    rng = np.random.default_rng(7)
    scale = np.array([2, 2, 2, 0.05, 0.05, 0.05, 0, 0, 0, 0, 0, 0, 5, 200])
    X = X + rng.normal(size=X.shape) * scale
    U = U + rng.normal(size=U.shape) * np.array([0.01, 0.02, 0.01, 0.005, 0.05])
    G = rng.normal(size=(len(trims), 3))
    xb = X.copy()
    xs = [tuple(x) for x in X]
    singles = [model_for_trim(p, t) for p, t in zip(plist, trims)]
    for _ in range(1000):
        xb = model.step(xb, U, G, 1e-3)
        xs = [m.step(x, tuple(u), tuple(g), 1e-3) for m, x, u, g in zip(singles, xs, U, G)]
    np.testing.assert_allclose(xb, np.array(xs), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(model.advance(X, U, 1000, G=G), xb, rtol=0, atol=0)
    np.testing.assert_allclose(model.rhs(X, U, G), np.array([m.rhs(tuple(x), tuple(u), tuple(g))
                                                             for m, x, u, g in zip(singles, X, U, G)]),
                               rtol=1e-12, atol=1e-12)


def test_batch_rejects_wrong_shapes(fleet):
    plist, trims = fleet
    model, X, U = batch_from_trims(plist, trims)
    with pytest.raises(ValueError, match=r"X: expected shape \(5, 14\), got \(4, 14\)"):
        model.step(X[:4], U)
    with pytest.raises(ValueError, match=r"U: expected shape \(5, 5\), got \(5, 4\)"):
        model.step(X, U[:, :4])
    with pytest.raises(ValueError, match=r"aircraft: expected 5 \(one per reference\), got 2"):
        BatchPlantModel([p.aircraft for p in plist[:2]], [t.reference for t in trims])
