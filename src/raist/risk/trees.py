"""A fitted binary gradient-boosted tree model as plain arrays, so that it is saved without pickle.

``TreeEnsemble.from_sklearn`` copies the trees of a fitted scikit-learn
``HistGradientBoostingClassifier`` (numeric features only, binary target) into flat node arrays;
``TreeEnsemble.predict_proba`` walks them with numpy and gives the classifier's P(class 1):
``expit(baseline + sum over trees of the leaf value reached)``, where a node sends a sample left
when its feature is ``<= threshold``, and a missing value (NaN) the way ``missing_left`` says
(scikit-learn's ``_predict_from_raw_data``). ``to_arrays`` / ``from_arrays`` turn it into named
numpy arrays for an ``.npz`` file. Only the installed scikit-learn is read here (its private
``_predictors`` and ``_baseline_prediction``), and only when fitting; prediction needs numpy only.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from raist.io import atomic_write

#: Node arrays of a ``TreeEnsemble``, in the order written to a file.
NODE_FIELDS: tuple[str, ...] = ("feature", "threshold", "missing_left", "left", "right",
                                "is_leaf", "value")


@dataclass(frozen=True)
class TreeEnsemble:
    """Binary gradient-boosted trees; node indices are global over all trees."""

    feature: np.ndarray  # int64 [M]: feature column tested at the node
    threshold: np.ndarray  # float64 [M]: go left when x <= threshold
    missing_left: np.ndarray  # bool [M]: where a NaN goes
    left: np.ndarray  # int64 [M]: global index of the left child
    right: np.ndarray  # int64 [M]: global index of the right child
    is_leaf: np.ndarray  # bool [M]
    value: np.ndarray  # float64 [M]: leaf value (log-odds contribution)
    roots: np.ndarray  # int64 [n_trees]: global index of each tree's root
    baseline: float  # initial log-odds
    n_features: int  # columns the model was fitted on

    @staticmethod
    def from_sklearn(model: Any) -> TreeEnsemble:
        """Copy a fitted binary ``HistGradientBoostingClassifier`` with numeric features.

        Raises:
            ValueError: naming what is not supported (multi-class, categorical splits).
        """
        if getattr(model, "n_trees_per_iteration_", None) != 1:
            raise ValueError("TreeEnsemble: expected a binary classifier (one tree per "
                             f"iteration), got {getattr(model, 'n_trees_per_iteration_', None)}")
        parts: dict[str, list[np.ndarray]] = {k: [] for k in NODE_FIELDS}
        roots, offset = [], 0
        for (predictor,) in model._predictors:
            nodes = predictor.nodes
            if nodes["is_categorical"].any():
                raise ValueError("TreeEnsemble: categorical splits are not supported; fit on "
                                 "numeric features only")
            roots.append(offset)
            parts["feature"].append(nodes["feature_idx"].astype(np.int64))
            parts["threshold"].append(nodes["num_threshold"].astype(np.float64))
            parts["missing_left"].append(nodes["missing_go_to_left"].astype(bool))
            parts["left"].append(nodes["left"].astype(np.int64) + offset)
            parts["right"].append(nodes["right"].astype(np.int64) + offset)
            parts["is_leaf"].append(nodes["is_leaf"].astype(bool))
            parts["value"].append(nodes["value"].astype(np.float64))
            offset += len(nodes)
        arrays = {k: np.concatenate(v) if v else np.zeros(0) for k, v in parts.items()}
        return TreeEnsemble(
            feature=arrays["feature"].astype(np.int64), threshold=arrays["threshold"],
            missing_left=arrays["missing_left"].astype(bool),
            left=arrays["left"].astype(np.int64), right=arrays["right"].astype(np.int64),
            is_leaf=arrays["is_leaf"].astype(bool), value=arrays["value"],
            roots=np.asarray(roots, np.int64),
            baseline=float(np.asarray(model._baseline_prediction).ravel()[0]),
            n_features=int(model.n_features_in_))

    @property
    def n_trees(self) -> int:
        """Number of trees (boosting iterations)."""
        return int(self.roots.shape[0])

    def head(self, k: int) -> TreeEnsemble:
        """The model of the first ``k`` boosting iterations (a staged prediction, no refit)."""
        k = max(0, min(int(k), self.n_trees))
        end = int(self.roots[k]) if k < self.n_trees else int(self.feature.shape[0])
        return TreeEnsemble(
            feature=self.feature[:end], threshold=self.threshold[:end],
            missing_left=self.missing_left[:end], left=self.left[:end],
            right=self.right[:end], is_leaf=self.is_leaf[:end], value=self.value[:end],
            roots=self.roots[:k], baseline=self.baseline, n_features=self.n_features)

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """Log-odds of class 1.

        Shape:
            X [S, n_features] -> [S].

        Raises:
            ValueError: when X has another number of columns.
        """
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise ValueError(f"TreeEnsemble: X expected shape [S, {self.n_features}], got "
                             f"{X.shape}; compute the features this model was fitted on")
        S = X.shape[0]
        if S == 0 or self.n_trees == 0:
            return np.full(S, self.baseline)
        idx = np.broadcast_to(self.roots, (S, self.n_trees)).copy()  # [S, n_trees]
        rows = np.arange(S)[:, None]  # [S, 1]
        for _ in range(self.feature.shape[0] + 1):  # a path is never longer than the nodes
            leaf = self.is_leaf[idx]
            if leaf.all():
                break
            x = X[rows, self.feature[idx]]  # [S, n_trees]
            with np.errstate(invalid="ignore"):
                go_left = np.where(np.isnan(x), self.missing_left[idx], x <= self.threshold[idx])
            idx = np.where(leaf, idx, np.where(go_left, self.left[idx], self.right[idx]))
        else:
            raise ValueError("TreeEnsemble: a tree has a cycle; the model is damaged")
        return self.baseline + self.value[idx].sum(axis=1)

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """P(class 1) = expit(log-odds).

        Shape:
            X [S, n_features] -> [S].
        """
        z = self.decision_function(X)
        return 1.0 / (1.0 + np.exp(-z))

    def to_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """Named arrays ``<prefix>.<field>`` for an ``.npz`` file."""
        out = {f"{prefix}.{k}": np.asarray(getattr(self, k)) for k in (*NODE_FIELDS, "roots")}
        out[f"{prefix}.scalars"] = np.array([self.baseline, float(self.n_features)])
        return out

    @staticmethod
    def from_arrays(arrays: Any, prefix: str) -> TreeEnsemble:
        """The inverse of ``to_arrays`` (``arrays``: a mapping such as ``np.load``'s result).

        Raises:
            KeyError: naming the missing array.
            ValueError: when node indices point outside the arrays.
        """
        def get(name: str) -> np.ndarray:
            key = f"{prefix}.{name}"
            if key not in arrays:
                raise KeyError(f"model file: array {key!r} missing; re-save the model")
            return np.asarray(arrays[key])

        scalars = get("scalars")
        trees = TreeEnsemble(
            feature=get("feature").astype(np.int64), threshold=get("threshold").astype(float),
            missing_left=get("missing_left").astype(bool), left=get("left").astype(np.int64),
            right=get("right").astype(np.int64), is_leaf=get("is_leaf").astype(bool),
            value=get("value").astype(float), roots=get("roots").astype(np.int64),
            baseline=float(scalars[0]), n_features=int(scalars[1]))
        M = trees.feature.shape[0]
        inner = ~trees.is_leaf
        bad = (any(getattr(trees, k).shape != (M,) for k in NODE_FIELDS)
               or (trees.roots.size and (trees.roots.min() < 0 or trees.roots.max() >= M))
               or np.any((trees.left[inner] < 0) | (trees.left[inner] >= M))
               or np.any((trees.right[inner] < 0) | (trees.right[inner] >= M))
               or np.any((trees.feature[inner] < 0) | (trees.feature[inner] >= trees.n_features)))
        if bad:
            raise ValueError(f"model file: trees {prefix!r} have node indices outside their "
                             "arrays; the file is damaged, re-save the model")
        return trees


class BoostingSettings(Protocol):
    """What ``fit_boosted`` reads of a config (``SupervisedTracksConfig``, ``ReleaseConfig``)."""

    @property
    def iterations(self) -> tuple[int, ...]:
        """Boosting iterations tried; the most of them is fitted, fewer are ``head`` views."""

    @property
    def learning_rate(self) -> float:
        """Shrinkage of each boosting step."""

    @property
    def max_leaf_nodes(self) -> int:
        """Leaves per tree."""

    @property
    def min_samples_leaf(self) -> int:
        """Rows per leaf, at least."""

    @property
    def l2_regularization(self) -> float:
        """L2 penalty on leaf values."""

    @property
    def seed(self) -> int:
        """``random_state`` of the classifier (fitting draws nothing)."""


def fit_boosted(X: np.ndarray, y: np.ndarray, settings: BoostingSettings) -> TreeEnsemble:
    """A scikit-learn ``HistGradientBoostingClassifier`` fitted on (X, y), as a ``TreeEnsemble``.

    ``max(settings.iterations)`` boosting iterations; no early stopping and no subsampling:
    the same rows give the same trees. A column without any value (all NaN) is set to 0, so
    that it is constant and never split on.

    Raises:
        ValueError: when ``y`` holds one class only.
    """
    from sklearn.ensemble import HistGradientBoostingClassifier

    if np.asarray(y).size == 0:
        raise ValueError("there are no training rows (no track in the training clips)")
    if len(np.unique(y)) < 2:
        raise ValueError(f"the training rows hold one class only ({int(np.asarray(y)[0])})")
    model = HistGradientBoostingClassifier(
        learning_rate=settings.learning_rate, max_iter=max(settings.iterations),
        max_leaf_nodes=settings.max_leaf_nodes, min_samples_leaf=settings.min_samples_leaf,
        l2_regularization=settings.l2_regularization, early_stopping=False,
        random_state=settings.seed)
    X = np.array(X, dtype=np.float64)
    X[:, np.isnan(X).all(axis=0)] = 0.0
    model.fit(X, np.asarray(y).astype(np.int64))
    return TreeEnsemble.from_sklearn(model)


def write_model_file(path: str | os.PathLike[str], header: dict[str, Any],
                     arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` and a JSON ``header`` as an ``.npz`` file (no pickle), atomically."""
    arrays = {**arrays, "header": np.frombuffer(json.dumps(header).encode("utf-8"), np.uint8)}
    with atomic_write(path) as handle, zipfile.ZipFile(handle, "w") as archive:
        for name, value in arrays.items():
            with archive.open(f"{name}.npy", "w") as member:
                np.lib.format.write_array(member, np.ascontiguousarray(value),
                                          allow_pickle=False)


def read_model_file(path: str | os.PathLike[str]) -> tuple[dict[str, Any], Any]:
    """The JSON header and the arrays (``np.load``'s mapping) of a ``write_model_file`` file.

    Raises:
        ValueError: when the file cannot be read as such a file (the message names why).
    """
    try:
        data = np.load(path, allow_pickle=False)
        header = json.loads(bytes(data["header"]).decode("utf-8"))
    except (OSError, ValueError, KeyError) as err:
        raise ValueError(str(err)) from None
    if not isinstance(header, dict):
        raise ValueError("its header is not a JSON object")
    return header, data


def check_header(path: str | os.PathLike[str], header: dict[str, Any],
                 expected: dict[str, Any], fix: str) -> None:
    """Refuse a model file whose header differs from ``expected`` in any field.

    Raises:
        ValueError: naming the first field that differs, what was expected and the ``fix``.
    """
    for key, want in expected.items():
        if header.get(key) != want:
            raise ValueError(f"{path}: header field {key!r} expected {want!r}, got "
                             f"{header.get(key)!r}; {fix}")
