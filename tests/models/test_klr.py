from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tactile_data.models import KernelLogisticRegression, PrototypeKLR, gaussian_kernel


def problem(seed: int, n: int = 40, d: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d))
    y = (X[:, 0] + 0.5 * X[:, 1] ** 2 + 0.4 * rng.normal(size=n) > 0.3).astype(int)
    if len(set(y)) < 2:
        y[0] = 1 - y[0]
    return X, y


@settings(deadline=None, max_examples=15)
@given(st.integers(0, 10_000), st.sampled_from([0.01, 0.1, 1.0]), st.sampled_from([0.5, 2.0, 8.0]), st.booleans())
def test_the_gradient_vanishes_at_the_solution(seed, c, sigma, intercept):
    X, y = problem(seed)
    model = KernelLogisticRegression(c=c, sigma=sigma, fit_intercept=intercept).fit(X, y)
    K = gaussian_kernel(X, X, sigma)
    p = 1 / (1 + np.exp(-(K @ model.dual_coef_ + model.intercept_)))
    gradient = K @ (p - y + 2 * c * model.dual_coef_)
    assert np.abs(gradient).max() < 1e-6 * max(1.0, len(y))
    if intercept:
        assert abs((p - y).sum()) < 1e-6


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_objective_is_what_scipy_reaches(seed):
    from scipy.optimize import minimize

    X, y = problem(seed)
    model = KernelLogisticRegression(c=0.1, sigma=2.0).fit(X, y)
    K = gaussian_kernel(X, X, 2.0)

    def loss(v: np.ndarray) -> tuple[float, np.ndarray]:
        p = 1 / (1 + np.exp(-(K @ v)))
        return model.objective(v, 0.0, K, y), K @ (p - y + 0.2 * v)

    best = minimize(loss, np.zeros(len(y)), jac=True, method="L-BFGS-B",
                    options={"maxiter": 20000, "ftol": 1e-16, "gtol": 1e-12})
    ours = model.objective(model.dual_coef_, 0.0, K, y)
    assert ours <= best.fun + 1e-7 and ours == pytest.approx(best.fun, rel=1e-6)


def test_scikit_learn_sees_a_classifier():
    from sklearn.base import clone
    from sklearn.model_selection import GridSearchCV, cross_val_score
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    X, y = problem(5, n=120)
    labels = np.where(y == 1, "stable", "unstable")
    model = KernelLogisticRegression(c=0.05, sigma=4.0)
    assert clone(model).get_params() == model.get_params()
    scores = cross_val_score(make_pipeline(StandardScaler(), model), X, labels, cv=4)
    assert scores.mean() > 0.75  # a noisy nonlinear rule, well above chance
    search = GridSearchCV(model, {"c": [0.01, 0.1], "sigma": [1.0, 4.0]}, cv=3).fit(X, labels)
    assert search.best_params_["c"] in (0.01, 0.1)
    proba = search.predict_proba(X)
    assert proba.shape == (120, 2) and np.allclose(proba.sum(1), 1)
    assert set(search.predict(X)) <= {"stable", "unstable"}


def test_bad_arguments_are_refused():
    X, y = problem(0)
    with pytest.raises(ValueError, match="two classes are needed"):
        KernelLogisticRegression().fit(X, np.zeros(len(y)))
    with pytest.raises(ValueError, match="c and sigma must be positive"):
        KernelLogisticRegression(sigma=0).fit(X, y)
    with pytest.raises(ValueError, match="no parameter 'gamma'"):
        KernelLogisticRegression().set_params(gamma=1)


def test_one_model_per_prototype_beats_one_for_all_where_the_rule_depends_on_the_shape():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(240, 2))
    prototypes = np.repeat([0, 1], 120)
    y = np.where(prototypes == 0, X[:, 0] > 0, X[:, 0] < 0).astype(int)  # the opposite rule per shape
    train, test = np.arange(240) % 4 != 0, np.arange(240) % 4 == 0
    shaped = PrototypeKLR(c=0.01, sigma=2.0).fit(X[train], y[train], prototypes[train])
    assert shaped.score(X[test], y[test], prototypes[test]) > 0.9
    assert shaped.shapeless_.score(X[test], y[test]) < 0.7  # one model for both shapes cannot tell
    unseen = shaped.predict(X[:5], np.full(5, 7))  # an unseen prototype: the shapeless model
    assert (unseen == shaped.shapeless_.predict(X[:5])).all()
