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

    def hessian(v: np.ndarray) -> np.ndarray:
        p = 1 / (1 + np.exp(-(K @ v)))
        return K @ ((p * (1 - p))[:, None] * K) + 0.2 * K

    # scipy's own Newton trust region with the exact Hessian: the ill-conditioned kernel takes L-BFGS thousands of
    # steps to the same point
    best = minimize(loss, np.zeros(len(y)), jac=True, hess=hessian, method="trust-exact", options={"gtol": 1e-10})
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


# --- Nyström ----------------------------------------------------------------------------------


@settings(deadline=None, max_examples=15)
@given(st.integers(0, 10_000), st.sampled_from([0.01, 0.1, 1.0]), st.sampled_from([0.5, 2.0, 8.0]), st.booleans())
def test_nystroem_on_every_point_is_the_exact_model(seed, c, sigma, intercept):
    X, y = problem(seed)
    exact = KernelLogisticRegression(c=c, sigma=sigma, fit_intercept=intercept).fit(X, y)
    low_rank = KernelLogisticRegression(c=c, sigma=sigma, fit_intercept=intercept, n_components=len(y)).fit(X, y)
    assert np.array_equal(low_rank.X_fit_, X) and low_rank.dual_coef_.shape == (len(y),)
    K = gaussian_kernel(X, X, sigma)
    best = exact.objective(exact.dual_coef_, exact.intercept_, K, y)
    assert exact.objective(low_rank.dual_coef_, low_rank.intercept_, K, y) == pytest.approx(best, rel=1e-8)
    np.testing.assert_allclose(low_rank.predict_proba(X), exact.predict_proba(X), atol=1e-5)


@settings(deadline=None, max_examples=15)
@given(st.integers(0, 10_000), st.sampled_from([0.01, 0.1, 1.0]), st.sampled_from([0.5, 2.0, 8.0]), st.booleans(),
       st.integers(3, 30))
def test_the_nystroem_gradient_vanishes_at_its_solution(seed, c, sigma, intercept, m):
    X, y = problem(seed)
    model = KernelLogisticRegression(c=c, sigma=sigma, fit_intercept=intercept, n_components=m).fit(X, y)
    assert len(model.X_fit_) == m and np.array_equal(model.X_fit_, X[model.landmark_indices_])
    phi = gaussian_kernel(X, model.X_fit_, sigma) @ model.normalization_
    f = phi @ model.coef_ + model.intercept_
    np.testing.assert_allclose(model.decision_function(X), f, atol=1e-9)  # dual_coef_ = normalization_ @ coef_
    p = 1 / (1 + np.exp(-f))
    gradient = phi.T @ (p - y) + 2 * c * model.coef_
    assert np.abs(gradient).max() < 1e-6 * max(1.0, len(y))
    if intercept:
        assert abs((p - y).sum()) < 1e-6
    else:
        assert model.intercept_ == 0


def test_nystroem_on_few_landmarks_costs_little_accuracy():
    X, y = problem(11, n=1200)
    train, test = slice(0, 800), slice(800, None)
    exact = KernelLogisticRegression(c=0.05, sigma=4.0).fit(X[train], y[train])
    low_rank = KernelLogisticRegression(c=0.05, sigma=4.0, n_components=40).fit(X[train], y[train])
    assert len(low_rank.dual_coef_) == 40
    assert exact.score(X[test], y[test]) > 0.8
    assert abs(low_rank.score(X[test], y[test]) - exact.score(X[test], y[test])) < 0.03
    assert (low_rank.predict(X[test]) == exact.predict(X[test])).mean() > 0.95
    other = KernelLogisticRegression(c=0.05, sigma=4.0, n_components=40, random_state=1).fit(X[train], y[train])
    assert not np.array_equal(other.landmark_indices_, low_rank.landmark_indices_)  # the seed draws them
    again = KernelLogisticRegression(c=0.05, sigma=4.0, n_components=40).fit(X[train], y[train])
    assert np.array_equal(again.dual_coef_, low_rank.dual_coef_)


def test_scikit_learn_takes_the_nystroem_model():
    from sklearn.base import clone
    from sklearn.model_selection import cross_val_score

    X, y = problem(5, n=120)
    model = KernelLogisticRegression(c=0.05, sigma=4.0, n_components=30, random_state=3)
    copy = clone(model)
    assert copy.get_params() == model.get_params() and copy.get_params()["n_components"] == 30
    assert repr(model) == ("KernelLogisticRegression(c=0.05, sigma=4.0, fit_intercept=False, n_components=30, "
                           "random_state=3)")
    assert cross_val_score(model, X, y, cv=4).mean() > 0.75
    with pytest.raises(ValueError, match="n_components must be positive"):
        KernelLogisticRegression(n_components=0).fit(X, y)
