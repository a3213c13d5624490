"""The learned map: a small MLP fitted with scikit-learn, kept as plain numpy weights.

Inputs are the goal position (x, y) (or, for data made the paper's way, the final state), the
outputs the knot unknowns y = [lambda(0); z(t_1); ...; z(t_M-1)] (see :mod:`solvers.ics`).
Both are standardised. The map is an affine least-squares part plus an MLP fitted to what the
affine part leaves, so that a handful of samples already gives a sensible (nearly linear)
model and the network only has to learn the curvature.

Why scikit-learn's ``MLPRegressor``: the network is tiny (the paper's one hidden layer of 17
neurons) and the data set has tens to hundreds of rows, where a full-batch quasi-Newton fit
(L-BFGS) is both more accurate and faster than stochastic gradient descent, and
``MLPRegressor`` offers exactly that on the CPU with no framework, GPU or compilation. Only
its fitted weights are kept: the model is saved as ``.npz`` arrays plus a JSON report (never a
pickle), and :class:`IcsModel` evaluates the forward pass in numpy, so predicting needs
neither scikit-learn nor trust in a file's code.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Activation = Literal["tanh", "logistic"]

#: Version of the saved format (``.npz`` keys and JSON report fields).
FORMAT_VERSION = 1


@dataclass
class IcsModel:
    """A fitted model and what it was fitted for.

    Attributes
    ----------
    x_mean, x_scale : input standardisation, shape (n_in,).
    y_mean, y_scale : output standardisation, shape (n_out,).
    affine : shape (n_in + 1, n_out), the least-squares affine map (last row the offset) in
        standardised units.
    weights, biases : the MLP layers (standardised units), input to output.
    activation : of the hidden layers ("tanh", the bipolar sigmoid, or "logistic").
    meta : the JSON report: scenario hash, goal region, knots, solver settings, errors, ...
    """

    x_mean: FloatArray
    x_scale: FloatArray
    y_mean: FloatArray
    y_scale: FloatArray
    affine: FloatArray
    weights: list[FloatArray]
    biases: list[FloatArray]
    activation: Activation = "tanh"
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_inputs(self) -> int:
        return int(self.x_mean.size)

    def predict(self, inputs: FloatArray) -> FloatArray:
        """Outputs for inputs of shape (n, n_in) (or (n_in,)), in physical units."""
        x = np.atleast_2d(np.asarray(inputs, dtype=float))
        s = (x - self.x_mean) / self.x_scale
        y = s @ self.affine[:-1] + self.affine[-1]
        h = s
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w + b
            if i < len(self.weights) - 1:
                h = np.tanh(h) if self.activation == "tanh" else 1.0 / (1.0 + np.exp(-h))
        out: FloatArray = (y + h) * self.y_scale + self.y_mean
        return out[0] if np.ndim(inputs) == 1 else out

    # ------------------------------------------------------------------ persistence
    def save(self, stem: Path) -> tuple[Path, Path]:
        """Write ``<stem>.npz`` (the weights) and ``<stem>.json`` (the report)."""
        stem.parent.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, FloatArray] = {
            "x_mean": self.x_mean,
            "x_scale": self.x_scale,
            "y_mean": self.y_mean,
            "y_scale": self.y_scale,
            "affine": self.affine,
        }
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            arrays[f"w{i}"] = w
            arrays[f"b{i}"] = b
        npz = stem.with_suffix(".npz")
        tmp = stem.with_suffix(".npz.tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)  # type: ignore[arg-type]
        tmp.replace(npz)
        report = {
            **self.meta,
            "format_version": FORMAT_VERSION,
            "activation": self.activation,
            "layers": len(self.weights),
        }
        js = stem.with_suffix(".json")
        tmp = stem.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(report, indent=2, sort_keys=True))
        tmp.replace(js)
        return npz, js


def load_model(stem: Path) -> IcsModel:
    """Read ``<stem>.npz`` and ``<stem>.json`` (plain arrays only: no pickle is loaded)."""
    meta: dict[str, Any] = json.loads(stem.with_suffix(".json").read_text())
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"model format {meta.get('format_version')!r} is not {FORMAT_VERSION} (retrain it)"
        )
    with np.load(stem.with_suffix(".npz"), allow_pickle=False) as data:
        layers = int(meta["layers"])
        return IcsModel(
            x_mean=data["x_mean"],
            x_scale=data["x_scale"],
            y_mean=data["y_mean"],
            y_scale=data["y_scale"],
            affine=data["affine"],
            weights=[data[f"w{i}"] for i in range(layers)],
            biases=[data[f"b{i}"] for i in range(layers)],
            activation=meta["activation"],
            meta=meta,
        )


def fit_model(
    inputs: FloatArray,
    outputs: FloatArray,
    hidden: tuple[int, ...] = (17,),
    activation: Activation = "tanh",
    alpha: float = 1e-6,
    seed: int = 0,
    max_iter: int = 4000,
) -> IcsModel:
    """Fit the affine part by least squares and the MLP (L-BFGS) to its residual.

    Parameters
    ----------
    inputs : shape (n, n_in).
    outputs : shape (n, n_out).
    hidden : widths of the hidden layers (the paper: one of 17); () for the affine map alone.
    activation : of the hidden layers.
    alpha : L2 penalty of the MLP weights (standardised units).
    """
    from sklearn.exceptions import ConvergenceWarning  # type: ignore[import-untyped]
    from sklearn.neural_network import MLPRegressor  # type: ignore[import-untyped]

    x = np.asarray(inputs, dtype=float)
    y = np.asarray(outputs, dtype=float)
    x_mean, x_scale = x.mean(axis=0), _spread(x)
    y_mean, y_scale = y.mean(axis=0), _spread(y)
    s = (x - x_mean) / x_scale
    t = (y - y_mean) / y_scale
    design = np.hstack([s, np.ones((s.shape[0], 1))])
    affine, *_ = np.linalg.lstsq(design, t, rcond=None)
    residual = t - design @ affine
    weights: list[FloatArray] = []
    biases: list[FloatArray] = []
    if hidden and x.shape[0] >= 2:
        import warnings

        net = MLPRegressor(
            hidden_layer_sizes=hidden,
            activation=activation,
            solver="lbfgs",
            alpha=alpha,
            max_iter=max_iter,
            tol=1e-12,
            random_state=seed,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            net.fit(s, residual)
        weights = [np.asarray(w, dtype=float) for w in net.coefs_]
        biases = [np.asarray(b, dtype=float) for b in net.intercepts_]
    if not weights:  # no hidden layer: a zero output layer keeps the forward pass uniform
        weights = [np.zeros((x.shape[1], y.shape[1]))]
        biases = [np.zeros(y.shape[1])]
    return IcsModel(x_mean, x_scale, y_mean, y_scale, affine, weights, biases, activation)


def _spread(a: FloatArray) -> FloatArray:
    """Standard deviation per column, 1 where a column is (nearly) constant."""
    sd = a.std(axis=0)
    scale = np.maximum(np.abs(a).max(axis=0), 1.0)
    out: FloatArray = np.where(sd > 1e-12 * scale, sd, 1.0)
    return out
