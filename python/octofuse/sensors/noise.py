"""Noise models: a sensor's measurement error as a Gaussian whose σ depends on the sensor's
own signal, ``p(z | x) = N(z; x, σ(I)²)``.

A :class:`NoiseModel` maps inputs ``I`` (named features of each measurement, see
:data:`INPUTS`) to σ in metres. Three kinds:

- ``rigid``: one constant σ (what a maximum-likelihood fit of a constant gives);
- ``learned``: a network with one hidden layer (tanh) and a softplus output,
  ``σ(I) = σ0 · softplus(w2 · tanh(W1ᵀ·n(I) + b1) + b2)``, ``n`` the input normalisation
  stored with the weights (``octofuse.eval.sensor_models.fit_learned`` trains it);
- ``table``: σ tabulated against one input, linear between the rows, constant beyond.

Sensors accept one (``DepthCamera(..., noise=model)``, ``LaserScanner(..., noise=model)``):
the simulator then renders that noise, and ``OccupancyMap.insert_depth_image(model=...)`` /
``insert_scan(model=...)`` derive each ray's inverse sensor model from it. Models are saved
to and read from JSON (:meth:`NoiseModel.save`, :meth:`NoiseModel.load`).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Mapping, Optional, Sequence

import numpy as np

from octofuse._support.files import write_bytes_atomic

FORMAT = "octofuse_noise_model"
VERSION = 1
KINDS = ("rigid", "learned", "table")

#: The inputs a model may use, and what each is. A camera can compute ``depth`` and
#: ``pixel_radius`` for every pixel, a laser ``range`` and ``bearing`` for every beam;
#: ``incidence`` needs the surface (the simulator and the training data have it, an insert
#: does not).
INPUTS = {
    "depth": "camera depth z along the optical axis, metres",
    "range": "laser range along the beam, metres",
    "pixel_radius": "distance of the pixel from the principal point over the focal length "
                    "(tan of the ray's angle off the optical axis)",
    "bearing": "laser beam angle, radians, counter-clockwise from the scanner's +x",
    "incidence": "angle between the ray and the surface normal, radians",
}

# below this σ (metres) a model's output is read as this value: keeps log σ finite
SIGMA_FLOOR = 1e-9


def softplus(a: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, a)


class NoiseModel:
    """σ as a function of named inputs; see the module docstring.

    Args:
        kind: "rigid", "learned" or "table".
        inputs: names from :data:`INPUTS`, in the column order of :meth:`sigma`'s array.
        sigma0: the rigid σ; the learned network's output scale.
        network: learned: ``mean``, ``std`` (input normalisation, k each), ``W1`` (k x h),
            ``b1`` (h), ``w2`` (h), ``b2`` (scalar).
        table: table: ``x`` (increasing) and ``sigma`` (> 0), same length.
        info: free-form facts about the fit (sample counts, log-likelihoods), kept in JSON.
    """

    def __init__(self, kind: str, inputs: Sequence[str], sigma0: float,
                 network: Optional[Mapping] = None, table: Optional[Mapping] = None,
                 info: Optional[Mapping] = None) -> None:
        if kind not in KINDS:
            raise ValueError(f"noise model kind must be one of {KINDS}, got {kind!r}")
        inputs = tuple(str(n) for n in inputs)
        if not inputs:
            raise ValueError("a noise model needs at least one input")
        unknown = [n for n in inputs if n not in INPUTS]
        if unknown:
            raise ValueError(f"unknown noise-model inputs {unknown}; known: {', '.join(INPUTS)}")
        if len(set(inputs)) != len(inputs):
            raise ValueError(f"noise-model inputs repeat: {list(inputs)}")
        if not (math.isfinite(sigma0) and sigma0 > 0):
            raise ValueError(f"sigma0 must be finite and > 0, got {sigma0}")
        self.kind, self.inputs, self.sigma0 = kind, inputs, float(sigma0)
        self.info = dict(info or {})
        self.network = None
        self.table = None
        k = len(inputs)
        if kind == "learned":
            if network is None:
                raise ValueError("a learned noise model needs its network")
            net = {key: np.asarray(network[key], float) for key in ("mean", "std", "W1", "b1", "w2")}
            net["b2"] = np.asarray(float(np.asarray(network["b2"], float).reshape(())))
            h = net["b1"].shape[0] if net["b1"].ndim == 1 else -1
            shapes = {"mean": (k,), "std": (k,), "W1": (k, h), "b1": (h,), "w2": (h,)}
            for key, shape in shapes.items():
                if net[key].shape != shape:
                    raise ValueError(f"learned noise model: {key} has shape {net[key].shape}, "
                                     f"expected {shape}")
                if not np.all(np.isfinite(net[key])):
                    raise ValueError(f"learned noise model: {key} is not finite")
            if not np.all(net["std"] > 0):
                raise ValueError("learned noise model: std must be > 0")
            self.network = net
        elif kind == "table":
            if table is None:
                raise ValueError("a table noise model needs its table")
            if k != 1:
                raise ValueError("a table noise model has exactly one input")
            x = np.asarray(table["x"], float)
            s = np.asarray(table["sigma"], float)
            if x.ndim != 1 or x.shape != s.shape or len(x) < 1:
                raise ValueError("table noise model: x and sigma must be 1-D of one length")
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(s)) and np.all(s > 0)):
                raise ValueError("table noise model: x must be finite and sigma finite, > 0")
            if np.any(np.diff(x) <= 0):
                raise ValueError("table noise model: x must be increasing")
            self.table = {"x": x, "sigma": s}

    # -- builders ----------------------------------------------------------------------
    @classmethod
    def rigid(cls, sigma: float, inputs: Sequence[str] = ("range",), **info) -> "NoiseModel":
        """One constant σ (metres)."""
        return cls("rigid", inputs, sigma, info=info)

    @classmethod
    def tabulated(cls, input: str, x, sigma, **info) -> "NoiseModel":
        """σ at the inputs ``x`` (increasing), linear between them, constant beyond."""
        s = np.asarray(sigma, float)
        return cls("table", (input,), float(np.median(s)) if s.size else 1.0,
                   table={"x": x, "sigma": s}, info=info)

    # -- evaluation --------------------------------------------------------------------
    def _matrix(self, inputs) -> np.ndarray:
        a = np.asarray(inputs, float)
        if a.ndim == 1 and len(self.inputs) == 1:
            a = a[:, None]
        if a.ndim != 2 or a.shape[1] != len(self.inputs):
            raise ValueError(f"noise model takes (N, {len(self.inputs)}) inputs "
                             f"({', '.join(self.inputs)}), got shape {a.shape}")
        return a

    def sigma(self, inputs) -> np.ndarray:
        """σ (N,) in metres for inputs (N, k) in the order of :attr:`inputs` ((N,) when
        k = 1). Non-finite inputs give NaN."""
        a = self._matrix(inputs)
        bad = ~np.all(np.isfinite(a), axis=1)
        a = np.where(np.isfinite(a), a, 0.0)
        if self.kind == "rigid":
            s = np.full(a.shape[0], self.sigma0)
        elif self.kind == "table":
            s = np.interp(a[:, 0], self.table["x"], self.table["sigma"])
        else:
            net = self.network
            hidden = np.tanh(np.einsum("nk,kh->nh", (a - net["mean"]) / net["std"], net["W1"])
                             + net["b1"])
            s = self.sigma0 * softplus(np.einsum("nh,h->n", hidden, net["w2"]) + net["b2"])
        s = np.maximum(s, SIGMA_FLOOR)
        return np.where(bad, np.nan, s)

    def sigma_of(self, **features) -> np.ndarray:
        """σ from features given by name (arrays of one shape); the result has that shape.
        Features the model does not use are ignored; a missing one is an error."""
        missing = [n for n in self.inputs if features.get(n) is None]
        if missing:
            raise ValueError(f"this noise model needs {', '.join(missing)} "
                             f"(it uses {', '.join(self.inputs)})")
        cols = np.broadcast_arrays(*(np.asarray(features[n], float) for n in self.inputs))
        shape = cols[0].shape
        return self.sigma(np.stack([c.ravel() for c in cols], -1)).reshape(shape)

    # -- files -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = {FORMAT: VERSION, "kind": self.kind, "inputs": list(self.inputs),
             "sigma0": self.sigma0}
        if self.network is not None:
            d["network"] = {k: (v.tolist() if v.ndim else float(v)) for k, v in self.network.items()}
        if self.table is not None:
            d["table"] = {k: v.tolist() for k, v in self.table.items()}
        d["info"] = _plain(self.info)
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> "NoiseModel":
        if not isinstance(d, Mapping) or d.get(FORMAT) != VERSION:
            raise ValueError(f"not an octofuse noise model (needs \"{FORMAT}\": {VERSION})")
        try:
            return cls(d["kind"], d["inputs"], float(d["sigma0"]), d.get("network"),
                       d.get("table"), d.get("info"))
        except (KeyError, TypeError) as e:
            raise ValueError(f"noise model is incomplete or malformed ({e!r})") from None

    def to_json(self, **kw) -> str:
        return json.dumps(self.to_dict(), **kw)

    def save(self, path: str | os.PathLike) -> Path:
        """Writes the model as JSON, atomically."""
        return write_bytes_atomic(Path(path), (self.to_json(indent=1) + "\n").encode())

    @classmethod
    def load(cls, path: str | os.PathLike) -> "NoiseModel":
        """Reads a model written by :meth:`save`; ValueError naming the file otherwise."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such noise-model file")
        try:
            return cls.from_dict(json.loads(p.read_text()))
        except (ValueError, UnicodeDecodeError) as e:
            raise ValueError(f"{p}: {e}") from None

    def __eq__(self, other) -> bool:
        return isinstance(other, NoiseModel) and self.to_json() == other.to_json()

    def __hash__(self) -> int:
        return hash(self.to_json())

    def __repr__(self) -> str:
        extra = ""
        if self.network is not None:
            extra = f", hidden={self.network['b1'].shape[0]}"
        elif self.table is not None:
            extra = f", rows={len(self.table['x'])}"
        return f"NoiseModel({self.kind!r}, inputs={list(self.inputs)}, sigma0={self.sigma0:.4g}{extra})"


def pixel_radius(width: int, height: int, fx: float, fy: float, cx: float, cy: float,
                 stride: int = 1) -> np.ndarray:
    """The ``pixel_radius`` input of every (strided) pixel of an image: (H', W')."""
    v, u = np.mgrid[0:height:stride, 0:width:stride]
    return np.hypot((u - cx) / fx, (v - cy) / fy)


def _plain(o):
    if isinstance(o, Mapping):
        return {str(k): _plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_plain(v) for v in o]
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    return o
