"""Kernel logistic regression (Hyttinen, Kragic, Detry, eq. 2-3).

p(stable | x) = 1 / (1 + exp(-f(x))), f(x) = sum_i v_i K(x, x_i) (+ b, off by default as in eq. 2),
with the Gaussian kernel K(x, x') = exp(-||x - x'||^2 / (2 sigma)), sigma the *variance* as the
paper writes it. The weights minimise

    L(v) = -sum_i log p(y_i | x_i; v) + c v^T K v

by Newton's method: the gradient is K (p - y + 2 c v) and the Hessian K (W K + 2 c I) with
W = diag(p (1 - p)), so the step solves the well-conditioned (W K + 2 c I) d = p - y + 2 c v (no
inverse of the possibly singular K), halved until L decreases. X is used as given: standardising
is the dataset's job (:class:`tactile_data.torch.MomentFeatureDataset`).

The API is scikit-learn's (``fit``, ``predict_proba``, ``predict``, ``decision_function``,
``score``, ``get_params`` / ``set_params``), so the model works in ``sklearn.model_selection``
and pipelines without scikit-learn being a dependency.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["KernelLogisticRegression", "PrototypeKLR", "gaussian_kernel"]


def gaussian_kernel(a: np.ndarray, b: np.ndarray, sigma: float) -> np.ndarray:
    """``K[i, j] = exp(-||a_i - b_j||^2 / (2 sigma))``, sigma the variance."""
    sq = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2 * a @ b.T
    return np.exp(-np.maximum(sq, 0.0) / (2 * sigma))


def _log1pexp(f: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, f)


class KernelLogisticRegression:
    """Kernel logistic regression, fitted by Newton's method.

    Args:
        c: The weight of the regulariser ``c v^T K v``.
        sigma: The Gaussian kernel's variance.
        fit_intercept: Add a bias b (not regularised); the paper has none.
        max_iter: Newton steps at most.
        tol: Stop when the objective improves by less than ``tol`` (relative).

    Attributes:
        dual_coef_: v, one weight per training point.
        intercept_: b (0 without ``fit_intercept``).
        classes_: The two labels, the second the positive one.
        n_iter_: Newton steps taken.
    """

    _estimator_type = "classifier"

    def __init__(self, c: float = 1.0, sigma: float = 1.0, fit_intercept: bool = False, max_iter: int = 100,
                 tol: float = 1e-10) -> None:
        self.c, self.sigma, self.fit_intercept, self.max_iter, self.tol = c, sigma, fit_intercept, max_iter, tol

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        return {"c": self.c, "sigma": self.sigma, "fit_intercept": self.fit_intercept, "max_iter": self.max_iter,
                "tol": self.tol}

    def set_params(self, **params: Any) -> KernelLogisticRegression:
        for name, value in params.items():
            if name not in self.get_params():
                raise ValueError(f"KernelLogisticRegression has no parameter {name!r}")
            setattr(self, name, value)
        return self

    def __sklearn_tags__(self) -> Any:
        """What scikit-learn (>= 1.6) asks of an estimator; only it calls this, so it is there."""
        from sklearn.utils import ClassifierTags, Tags, TargetTags

        return Tags(estimator_type="classifier", target_tags=TargetTags(required=True),
                    classifier_tags=ClassifierTags())

    def __repr__(self) -> str:
        return f"KernelLogisticRegression(c={self.c}, sigma={self.sigma}, fit_intercept={self.fit_intercept})"

    def objective(self, v: np.ndarray, b: float, K: np.ndarray, y: np.ndarray) -> float:
        """L(v) = -sum log p(y_i | x_i) + c v^T K v (y in {0, 1})."""
        f = K @ v + b
        return float((_log1pexp(f) - y * f).sum() + self.c * v @ K @ v)

    def fit(self, X: Any, y: Any) -> KernelLogisticRegression:
        """Fits v (and b) to ``X [n, d]`` and two-class labels ``y``.

        Raises:
            ValueError: Not two classes, c or sigma not positive, or X and y of other lengths.
        """
        X, labels = np.asarray(X, np.float64), np.asarray(y)
        if X.ndim != 2 or len(X) != len(labels):
            raise ValueError(f"X must be [n, d] with one label each, not {X.shape} and {labels.shape}")
        if self.c <= 0 or self.sigma <= 0:
            raise ValueError(f"c and sigma must be positive, not c={self.c}, sigma={self.sigma}")
        self.classes_ = np.unique(labels)
        if len(self.classes_) != 2:
            raise ValueError(f"two classes are needed, y has {len(self.classes_)}")
        target = (labels == self.classes_[1]).astype(np.float64)
        K = gaussian_kernel(X, X, self.sigma)
        n = len(X)
        v, b = np.zeros(n), 0.0
        loss = self.objective(v, b, K, target)
        self.n_iter_ = 0
        for self.n_iter_ in range(1, self.max_iter + 1):
            p = 1 / (1 + np.exp(-(K @ v + b)))
            w = p * (1 - p)
            residual = p - target + 2 * self.c * v
            if self.fit_intercept:  # [[W K + 2c I, W 1], [1^T W K, 1^T W 1]] [dv; db] = [residual; sum(p - y)]
                system = np.block([[w[:, None] * K + 2 * self.c * np.eye(n), w[:, None]],
                                   [(w @ K)[None, :], np.array([[w.sum() + 1e-12]])]])
                step = np.linalg.solve(system, np.append(residual, (p - target).sum()))
                dv, db = step[:n], float(step[n])
            else:
                dv, db = np.linalg.solve(w[:, None] * K + 2 * self.c * np.eye(n), residual), 0.0
            scale = 1.0
            while True:  # halve the step until the objective decreases
                candidate = self.objective(v - scale * dv, b - scale * db, K, target)
                if candidate <= loss or scale < 1e-8:
                    break
                scale /= 2
            v, b = v - scale * dv, b - scale * db
            done = loss - candidate <= self.tol * max(1.0, abs(loss))
            loss = candidate
            if done:
                break
        self.X_fit_, self.dual_coef_, self.intercept_ = X, v, b
        return self

    def decision_function(self, X: Any) -> np.ndarray:
        """f(x) = sum_i v_i K(x, x_i) + b."""
        return gaussian_kernel(np.asarray(X, np.float64), self.X_fit_, self.sigma) @ self.dual_coef_ + self.intercept_

    def predict_proba(self, X: Any) -> np.ndarray:
        """``[n, 2]``: p of ``classes_[0]`` and of ``classes_[1]``."""
        p = 1 / (1 + np.exp(-self.decision_function(X)))
        return np.stack([1 - p, p], axis=1)

    def predict(self, X: Any) -> np.ndarray:
        return self.classes_[(self.decision_function(X) > 0).astype(int)]

    def score(self, X: Any, y: Any) -> float:
        """Accuracy."""
        return float((self.predict(X) == np.asarray(y)).mean())


class PrototypeKLR:
    """One :class:`KernelLogisticRegression` per shape prototype (Hyttinen et al. eq. 4): a grasp is
    judged by the model of its prototype; prototypes unseen in training fall back to a model fitted
    on every grasp (the paper's "no shape" model, also :attr:`shapeless_`).

    Args:
        **params: The parameters of every model (``c``, ``sigma``, ...).
    """

    def __init__(self, **params: Any) -> None:
        self.params = params

    def fit(self, X: Any, y: Any, prototypes: Any) -> PrototypeKLR:
        """Fits a model per prototype (one whose grasps are all of one class predicts that class)."""
        X, y, prototypes = np.asarray(X, np.float64), np.asarray(y), np.asarray(prototypes)
        self.shapeless_ = KernelLogisticRegression(**self.params).fit(X, y)
        self.models_: dict[Any, KernelLogisticRegression | Any] = {}
        for prototype in np.unique(prototypes):
            chosen = prototypes == prototype
            classes = np.unique(y[chosen])
            self.models_[prototype] = (KernelLogisticRegression(**self.params).fit(X[chosen], y[chosen])
                                       if len(classes) == 2 else classes[0])
        return self

    def predict(self, X: Any, prototypes: Any) -> np.ndarray:
        X, prototypes = np.asarray(X, np.float64), np.asarray(prototypes)
        out = self.shapeless_.predict(X)
        for prototype, model in self.models_.items():
            chosen = prototypes == prototype
            if chosen.any():
                out[chosen] = model.predict(X[chosen]) if isinstance(model, KernelLogisticRegression) else model
        return out

    def score(self, X: Any, y: Any, prototypes: Any) -> float:
        """Accuracy."""
        return float((self.predict(X, prototypes) == np.asarray(y)).mean())
