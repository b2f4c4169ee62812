"""Sensor noise models learned from data by maximum likelihood (the third source paper).

A sensor's error is Gaussian with a σ that depends on its own signal:
``p(z | x) = N(z; x, σ(I)²)``. Given pairs (measured z, true x) and each measurement's inputs
I (depth, range, pixel radius, ...):

- :func:`fit_rigid`: one constant σ, ``σ̂² = mean((z − x)²)`` (the ML estimate);
- :func:`fit_learned`: σ(I) a network with one hidden layer (5 tanh nodes by default) and a
  softplus output, weights maximising ``Σ log N(z_i; x_i, σ(I_i)²)`` — no target σ is
  needed. Inputs are normalised (mean, std of the training inputs, kept in the model); the
  likelihood is maximised by L-BFGS (scipy) from several seeded starts, the best kept.

Both return a :class:`~octofuse.sensors.noise.NoiseModel`, whose ``info`` holds the fit's figures:
the training and held-out log-likelihoods (a seeded share of the pairs is held out — whole
frames or scans when the pairs know theirs — so overfitting shows). :func:`likelihood_ratio` compares two models on the same pairs.

**Likelihood ratio.** The source reports the learned model "raising the likelihood" by
1.21/1.10/1.13 (stereo x/y/z) and 3.67/27.4/2.34e4 (IR) without saying over how many samples.
The total likelihood ratio of n samples is the n-th power of the per-sample geometric mean,
astronomically large for any n in the thousands, so the source's figures can only be
per-sample: we report ``ratio = exp(mean_i(log p_learned(z_i) − log p_rigid(z_i)))``, the
geometric mean of the per-sample likelihood ratios, on the held-out pairs (and the total
``log10`` ratio beside it).

Training pairs (each function's docstring says what its "truth" is and its own error):
:func:`simulated_camera_samples`, :func:`simulated_laser_samples` (truth: the noiseless ray
cast), :func:`tum_samples` (real Kinect frames against planes fitted to other frames),
:func:`laser_line_samples` (real laser scans against lines fitted to neighbouring beams).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Optional, Sequence

import numpy as np

from octofuse._support.extras import require
from octofuse.sensors.filters import plane_draws
from octofuse.sensors.noise import NoiseModel, pixel_radius, softplus

LOG_2PI = math.log(2 * math.pi)


# -- training pairs ---------------------------------------------------------------------
@dataclass
class Samples:
    """Training pairs: measured ``z``, true ``x`` (metres) and the inputs of each pair."""

    z: np.ndarray
    x: np.ndarray
    inputs: dict  # name -> (N,) array
    source: str = ""
    truth: str = ""  # what the truth is, and its own error
    truth_sigma: Optional[float] = None  # typical σ of the truth itself (metres), if known
    extra: dict = field(default_factory=dict)
    group: Optional[np.ndarray] = None  # (N,) frame or scan of each pair: held out together

    def __post_init__(self) -> None:
        self.z = np.asarray(self.z, float)
        self.x = np.asarray(self.x, float)
        if self.group is not None:
            self.group = np.asarray(self.group, np.int64)
            if self.group.shape != self.z.shape:
                raise ValueError(f"group has shape {self.group.shape}, expected {self.z.shape}")
        self.inputs = {k: np.asarray(v, float) for k, v in self.inputs.items()}
        if self.z.shape != self.x.shape or self.z.ndim != 1:
            raise ValueError("z and x must be 1-D arrays of one length")
        for k, v in self.inputs.items():
            if v.shape != self.z.shape:
                raise ValueError(f"input {k!r} has shape {v.shape}, expected {self.z.shape}")

    def __len__(self) -> int:
        return len(self.z)

    def matrix(self, names: Sequence[str]) -> np.ndarray:
        missing = [n for n in names if n not in self.inputs]
        if missing:
            raise ValueError(f"samples have no input {missing}; they have {list(self.inputs)}")
        return np.stack([self.inputs[n] for n in names], -1)

    def subset(self, index) -> "Samples":
        return Samples(self.z[index], self.x[index], {k: v[index] for k, v in self.inputs.items()},
                       self.source, self.truth, self.truth_sigma, dict(self.extra),
                       None if self.group is None else self.group[index])

    @staticmethod
    def concatenate(parts: Sequence["Samples"]) -> "Samples":
        """One set of pairs; each part (a frame, a scan) becomes a group."""
        names = list(parts[0].inputs)
        return Samples(np.concatenate([p.z for p in parts]), np.concatenate([p.x for p in parts]),
                       {n: np.concatenate([p.inputs[n] for p in parts]) for n in names},
                       parts[0].source, parts[0].truth, parts[0].truth_sigma, dict(parts[0].extra),
                       np.concatenate([np.full(len(p), i) for i, p in enumerate(parts)]))


# -- likelihoods -------------------------------------------------------------------------
def log_likelihoods(sigma, z, x) -> np.ndarray:
    """Per-sample ``log N(z_i; x_i, σ_i²)``."""
    s = np.asarray(sigma, float)
    r = np.asarray(z, float) - np.asarray(x, float)
    return -0.5 * LOG_2PI - np.log(s) - 0.5 * np.square(r / s)


def model_log_likelihoods(model: NoiseModel, inputs, z, x) -> np.ndarray:
    return log_likelihoods(model.sigma(_inputs_matrix(model.inputs, inputs, len(z))), z, x)


def likelihood_ratio(learned: NoiseModel, rigid: NoiseModel, inputs, z, x) -> dict:
    """How much ``learned`` raises the likelihood of the pairs over ``rigid``:
    ``ratio`` (per sample, the geometric mean of the per-sample ratios), ``log10_total``
    (the whole set's), the mean log-likelihood of each and n."""
    a = model_log_likelihoods(learned, inputs, z, x)
    b = model_log_likelihoods(rigid, inputs, z, x)
    d = a - b
    return {"ratio": float(np.exp(d.mean())), "log10_total": float(d.sum() / math.log(10)),
            "mean_log_likelihood_learned": float(a.mean()),
            "mean_log_likelihood_rigid": float(b.mean()), "n": int(len(d))}


def split(n: int, heldout: float = 0.2, seed: int = 0,
          groups: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray]:
    """A seeded (train, held-out) split of n pairs: a ``heldout`` share of the pairs, or,
    with ``groups`` (the frame or scan of each pair), that share of the groups, whole — so
    the held-out pairs come from frames the fit never saw."""
    if not 0.0 <= heldout < 1.0:
        raise ValueError(f"heldout must lie in [0, 1), got {heldout}")
    rng = np.random.default_rng(seed)
    if groups is not None:
        g = np.asarray(groups)
        names = np.unique(g)
        if len(names) > 1:
            k = min(len(names) - 1, max(1 if heldout > 0 else 0, int(round(heldout * len(names)))))
            held_names = rng.permutation(names)[:k]
            held = np.isin(g, held_names)
            return np.nonzero(~held)[0], np.nonzero(held)[0]
    order = rng.permutation(n)
    k = int(round(heldout * n))
    return np.sort(order[k:]), np.sort(order[:k])


def _inputs_matrix(names, inputs, n) -> np.ndarray:
    if isinstance(inputs, Samples):
        return inputs.matrix(names)
    if isinstance(inputs, Mapping):
        return np.stack([np.asarray(inputs[k], float) for k in names], -1)
    a = np.asarray(inputs, float)
    if a.ndim == 1:
        a = a[:, None]
    if a.shape != (n, len(names)):
        raise ValueError(f"inputs have shape {a.shape}, expected ({n}, {len(names)})")
    return a


def _check_pairs(z, x):
    z = np.asarray(z, float)
    x = np.asarray(x, float)
    if z.shape != x.shape or z.ndim != 1:
        raise ValueError("z and x must be 1-D arrays of one length")
    if len(z) < 10:
        raise ValueError(f"need at least 10 pairs to fit a noise model, got {len(z)}")
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(x))):
        raise ValueError("z and x must be finite")
    return z, x


def _summary(train_ll: np.ndarray, held_ll: np.ndarray, z, x) -> dict:
    r = z - x
    return {"n_train": int(len(train_ll)), "n_heldout": int(len(held_ll)),
            "log_likelihood": float(train_ll.sum()),
            "mean_log_likelihood": float(train_ll.mean()),
            "heldout_mean_log_likelihood": float(held_ll.mean()) if len(held_ll) else None,
            "residual_mean": float(r.mean()), "residual_rms": float(np.sqrt(np.mean(r * r)))}


# -- fits --------------------------------------------------------------------------------
def fit_rigid(z, x, inputs: Sequence[str] = ("range",), heldout: float = 0.2,
              seed: int = 0, groups: Optional[np.ndarray] = None) -> NoiseModel:
    """One constant σ by maximum likelihood: ``σ̂ = sqrt(mean((z − x)²))`` over the training
    share of the pairs (:func:`split`). ``inputs`` only names the model's inputs (it ignores
    them)."""
    z, x = _check_pairs(z, x)
    train, held = split(len(z), heldout, seed, groups)
    r = z[train] - x[train]
    sigma = float(np.sqrt(np.mean(r * r)))
    if not sigma > 0:
        raise ValueError("the residuals are all zero: no noise to model")
    info = _summary(log_likelihoods(sigma, z[train], x[train]),
                    log_likelihoods(sigma, z[held], x[held]), z[train], x[train])
    return NoiseModel.rigid(sigma, inputs, fit="rigid", heldout=heldout, seed=seed, **info)


def _unpack(theta, k, h):
    W1 = theta[:k * h].reshape(k, h)
    b1 = theta[k * h:k * h + h]
    w2 = theta[k * h + h:k * h + 2 * h]
    return W1, b1, w2, theta[-1]


def _nll_and_grad(theta, X, r2, s0, k, h, decay):
    # einsum, not @: these matrices are tiny, and a threaded BLAS only adds overhead
    W1, b1, w2, b2 = _unpack(theta, k, h)
    H = np.tanh(np.einsum("nk,kh->nh", X, W1) + b1)
    a = np.einsum("nh,h->n", H, w2) + b2
    sp = softplus(a)
    sigma = s0 * sp + 1e-12
    n = len(r2)
    nll = np.sum(np.log(sigma) + 0.5 * r2 / sigma ** 2) / n
    nll += 0.5 * decay * (np.sum(W1 ** 2) + np.sum(w2 ** 2))
    g_sigma = (1.0 / sigma - r2 / sigma ** 3) / n
    g_a = g_sigma * s0 / (1.0 + np.exp(-a))  # d softplus = sigmoid
    g_w2 = np.einsum("nh,n->h", H, g_a) + decay * w2
    g_b2 = g_a.sum()
    g_pre = (g_a[:, None] * w2[None, :]) * (1.0 - H * H)
    g_W1 = np.einsum("nk,nh->kh", X, g_pre) + decay * W1
    g_b1 = g_pre.sum(axis=0)
    return nll, np.concatenate([g_W1.ravel(), g_b1, g_w2, [g_b2]])


def fit_learned(inputs, z, x, hidden: int = 5, names: Optional[Sequence[str]] = None,
                restarts: int = 5, heldout: float = 0.2, seed: int = 0,
                weight_decay: float = 1e-4, max_iterations: int = 400,
                max_samples: Optional[int] = 20000,
                groups: Optional[np.ndarray] = None) -> NoiseModel:
    """σ(inputs) by maximum likelihood: a network with one hidden layer of ``hidden`` tanh
    nodes and a softplus output scaled by the rigid σ (so the start ``w2 = 0`` is the rigid
    model). ``inputs`` is a mapping name -> (N,) array, a :class:`Samples`, or an (N, k)
    array with ``names``.

    ``restarts`` seeded random starts, each minimised by L-BFGS-B with the exact gradient;
    the one with the lowest training negative log-likelihood is kept. ``weight_decay`` is a
    small L2 penalty on the weights (keeps the tanh nodes out of saturation). At most
    ``max_samples`` training pairs are used (a seeded subset; None: all), which keeps a fit
    to seconds. The held-out share is :func:`split`'s (by ``groups``, or a Samples' groups).
    """
    minimize = require("scipy.optimize", "learned sensor models (octofuse.eval.sensor_models)"
                       ).minimize

    z, x = _check_pairs(z, x)
    if isinstance(inputs, Samples):
        if groups is None:
            groups = inputs.group
        names = tuple(names or inputs.inputs)
        X = inputs.matrix(names)
    elif isinstance(inputs, Mapping):
        names = tuple(names or inputs)
        X = np.stack([np.asarray(inputs[k], float) for k in names], -1)
    else:
        if names is None:
            raise ValueError("name the columns of an input array (names=...)")
        names = tuple(names)
        X = _inputs_matrix(names, inputs, len(z))
    if X.shape[0] != len(z):
        raise ValueError(f"{X.shape[0]} inputs for {len(z)} pairs")
    if not np.all(np.isfinite(X)):
        raise ValueError("inputs must be finite")
    if int(hidden) != hidden or hidden < 1:
        raise ValueError(f"hidden must be a whole number >= 1, got {hidden}")
    if int(restarts) != restarts or restarts < 1:
        raise ValueError(f"restarts must be a whole number >= 1, got {restarts}")
    k, h = X.shape[1], int(hidden)
    train, held = split(len(z), heldout, seed, groups)
    rng = np.random.default_rng(seed)
    fit_index = train
    if max_samples is not None and len(train) > max_samples:
        fit_index = np.sort(rng.choice(train, max_samples, replace=False))
    Xt, rt = X[fit_index], z[fit_index] - x[fit_index]
    mean, std = Xt.mean(axis=0), Xt.std(axis=0)
    std = np.where(std > 0, std, 1.0)
    Xn = (Xt - mean) / std
    s0 = float(np.sqrt(np.mean(rt * rt)))
    if not s0 > 0:
        raise ValueError("the residuals are all zero: no noise to model")
    r2 = rt * rt
    b2_rigid = math.log(math.e - 1.0)  # softplus(b2) = 1: the rigid σ
    runs = []
    for i in range(int(restarts)):
        theta0 = np.concatenate([rng.normal(0, 1.0, k * h), rng.normal(0, 1.0, h),
                                 rng.normal(0, 0.5, h) if i else np.zeros(h), [b2_rigid]])
        res = minimize(_nll_and_grad, theta0, args=(Xn, r2, s0, k, h, weight_decay), jac=True,
                       method="L-BFGS-B", options={"maxiter": int(max_iterations)})
        runs.append((float(res.fun), res.x, int(res.nit)))
    best = min(runs, key=lambda t: t[0])
    W1, b1, w2, b2 = _unpack(best[1], k, h)
    net = {"mean": mean, "std": std, "W1": W1, "b1": b1, "w2": w2, "b2": float(b2)}
    model = NoiseModel("learned", names, s0, network=net)
    ll_train = log_likelihoods(model.sigma(X[train]), z[train], x[train])
    ll_held = log_likelihoods(model.sigma(X[held]), z[held], x[held])
    model.info = {"fit": "learned", "hidden": h, "restarts": int(restarts), "heldout": heldout,
                  "seed": seed, "weight_decay": weight_decay, "n_fit": int(len(fit_index)),
                  "restart_objectives": [r[0] for r in runs],
                  "restart_iterations": [r[2] for r in runs],
                  **_summary(ll_train, ll_held, z[train], x[train])}
    return model


@dataclass
class FitReport:
    """A rigid and a learned fit of one sensor's pairs, and how they compare."""

    name: str
    samples: Samples
    rigid: NoiseModel
    learned: NoiseModel
    train: dict  # likelihood_ratio on the training pairs
    heldout: dict  # likelihood_ratio on the held-out pairs

    def row(self) -> dict:
        return {"sensor": self.name, "pairs": len(self.samples),
                "rigid_sigma_mm": 1000 * self.rigid.sigma0,
                "ratio_train": self.train["ratio"], "ratio_heldout": self.heldout["ratio"],
                "heldout_ll_rigid": self.heldout["mean_log_likelihood_rigid"],
                "heldout_ll_learned": self.heldout["mean_log_likelihood_learned"]}


def fit_both(name: str, samples: Samples, names: Sequence[str], hidden: int = 5,
             restarts: int = 5, heldout: float = 0.2, seed: int = 0, **kw) -> FitReport:
    """Fits the rigid and the learned model to the same pairs (same split) and compares
    them on the training and the held-out share (whole frames/scans when the samples have
    groups)."""
    rigid = fit_rigid(samples.z, samples.x, names, heldout, seed, samples.group)
    learned = fit_learned(samples, samples.z, samples.x, hidden, names, restarts, heldout, seed,
                          **kw)
    train, held = split(len(samples), heldout, seed, samples.group)
    t, h = samples.subset(train), samples.subset(held)
    return FitReport(name, samples, rigid, learned,
                     likelihood_ratio(learned, rigid, t, t.z, t.x),
                     likelihood_ratio(learned, rigid, h, h.z, h.x))


def sigma_recovery(model: NoiseModel, true_sigma, inputs) -> dict:
    """How far a model's σ is from a known σ at the given inputs (mapping name -> array):
    the largest and the RMS relative error."""
    s = model.sigma_of(**inputs)
    t = np.asarray(true_sigma, float)
    rel = s / t - 1.0
    return {"max_relative_error": float(np.max(np.abs(rel))),
            "rms_relative_error": float(np.sqrt(np.mean(rel * rel)))}


# -- training data: the simulator ------------------------------------------------------------
def _scene_and_rig(scene, rig):
    from octofuse.eval.scenes import Scene
    from octofuse.eval.simulator import rig_by_name

    scene = Scene.load(scene) if isinstance(scene, str) else scene
    return scene, rig_by_name(rig or scene.rig)


def _bodies(scene, trajectory, frames, repeats):
    """Body poses: the named trajectory (default: the scene's longest), its first
    ``frames``, each repeated ``repeats`` times (fresh noise every time)."""
    if trajectory is None:
        trajectory = max(scene.trajectories, key=lambda k: len(scene.trajectories[k]))
    if trajectory not in scene.trajectories:
        raise ValueError(f"scene {scene.name!r} has no trajectory {trajectory!r}")
    bodies = list(scene.trajectories[trajectory])
    if frames is not None:
        bodies = bodies[:frames]
    return [b for b in bodies for _ in range(int(repeats))]


def simulated_camera_samples(scene="kinect_laser_room", camera=None, trajectory=None,
                             seed: int = 0, stride: int = 4, frames: Optional[int] = None,
                             repeats: int = 1, rig: Optional[str] = None) -> Samples:
    """Pairs from the simulator: each (strided) pixel's noisy depth z against the noiseless
    ray cast x of the same pixel, for the rig's camera along a scene trajectory (default: its
    longest; each pose ``repeats`` times with fresh noise).

    ``camera`` replaces the rig's camera (e.g. one with a ``noise=`` model; its noise is what
    is rendered). Truth: the exact depth of the mesh along the pixel's ray (float64 ray cast
    of float32 triangles, error below 1 µm). Inputs: ``depth`` (the measured z, the sensor's
    own signal), ``pixel_radius``, ``incidence``.
    """
    from octofuse.eval.simulator import Simulator
    from octofuse.sensors import DepthCamera

    scene, rig_obj = _scene_and_rig(scene, rig)
    name = next(n for n, s in rig_obj.sensors.items() if isinstance(s, DepthCamera))
    cam = camera or rig_obj.sensors[name]
    bodies = _bodies(scene, trajectory, frames, repeats)
    sim = Simulator(scene, seed=seed, dropout=0.0)
    radius = pixel_radius(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy)
    parts = []
    for body in bodies:
        pose = rig_obj.pose_of(name, body)
        z, x = sim.depth_image(cam, pose, return_truth=True)
        z, x = z[::stride, ::stride].astype(float), x[::stride, ::stride]
        rad = radius[::stride, ::stride]
        ok = (z > 0) & (x > 0)
        parts.append(Samples(z[ok], x[ok], {"depth": z[ok], "pixel_radius": rad[ok]}))
    out = Samples.concatenate(parts)
    out.source = f"simulated {cam.name} in {scene.name}, {len(bodies)} frames, stride {stride}"
    out.truth = "the noiseless ray cast of the same pixel (exact up to float32 geometry, < 1 µm)"
    out.truth_sigma = 0.0
    return out


def simulated_laser_samples(scene="kinect_laser_room", scanner=None, trajectory=None,
                            seed: int = 0, frames: Optional[int] = None, repeats: int = 1,
                            rig: Optional[str] = None) -> Samples:
    """Pairs from the simulator: each beam's noisy range z against its noiseless ray cast
    x, for the rig's laser along a scene trajectory (default: its longest; each pose
    ``repeats`` times), ``scanner`` replacing the rig's laser.
    Inputs: ``range`` (the measured r) and ``bearing``."""
    from octofuse.eval.simulator import Simulator
    from octofuse.sensors import LaserScanner

    scene, rig_obj = _scene_and_rig(scene, rig)
    name = next(n for n, s in rig_obj.sensors.items() if isinstance(s, LaserScanner))
    las = scanner or rig_obj.sensors[name]
    bodies = _bodies(scene, trajectory, frames, repeats)
    sim = Simulator(scene, seed=seed, dropout=0.0)
    parts = []
    for body in bodies:
        r, t = sim.scan(las, rig_obj.pose_of(name, body), return_truth=True)
        ok = np.isfinite(r) & np.isfinite(t)
        parts.append(Samples(r[ok], t[ok], {"range": r[ok], "bearing": las.angles[ok]}))
    out = Samples.concatenate(parts)
    out.source = f"simulated {las.name} in {scene.name}, {len(bodies)} scans"
    out.truth = "the noiseless ray cast of the same beam (exact up to float32 geometry, < 1 µm)"
    out.truth_sigma = 0.0
    return out


# -- training data: real captures ------------------------------------------------------------
def _ransac_plane(points, rng, iterations, tolerance):
    best, best_n = None, 0
    for a, normal in plane_draws(points, rng, iterations, min_cross=1e-9):
        count = int(np.sum(np.abs((points - a) @ normal) < tolerance))
        if count > best_n:
            best, best_n = (normal, float(normal @ a)), count
    normal, d = best
    inliers = np.abs(points @ normal - d) < tolerance
    # refine by least squares (PCA) on the inliers
    p = points[inliers]
    centre = p.mean(axis=0)
    w, v = np.linalg.eigh(np.cov((p - centre).T))
    normal = v[:, 0]
    return normal, float(normal @ centre), inliers


def _tum_cloud(frame, stride):
    cam = frame.camera
    d = frame.depth[::stride, ::stride].astype(float) / cam.depth_scale
    v, u = np.mgrid[0:cam.height:stride, 0:cam.width:stride]
    ok = d > 0
    rays = np.stack([(u[ok] - cam.cx) / cam.fx, (v[ok] - cam.cy) / cam.fy, np.ones(ok.sum())], -1)
    world = (rays * d[ok][:, None]) @ frame.pose[:3, :3].T + frame.pose[:3, 3]
    return world, d[ok], rays


def tum_samples(folder, method: str = "local", stride: int = 4, reference_stride: int = 8,
                neighbours: int = 30, max_curvature: float = 0.1, max_residual: float = 0.1,
                planes: int = 3, band: float = 0.03, seed: int = 0,
                iterations: int = 300) -> Samples:
    """Pairs from real Kinect frames of a TUM RGB-D folder: the **odd** frames' pixels
    against a reference built from the **even** frames' points (world frame, motion-capture
    poses). x is the depth at which the pixel's ray meets the reference surface.

    ``method="local"`` (default): the reference surface at a pixel is the plane fitted (least
    squares) to the ``neighbours`` nearest even-frame points of its measured point; pixels
    whose neighbourhood is not flat (curvature λ_min/Σλ above ``max_curvature``: edges,
    corners, small objects) are left out. ``method="planes"``: the ``planes`` largest planes of
    the even frames' cloud (RANSAC, 2 cm, refined) and pixels within ``band`` of one.
    Residuals beyond ``max_residual`` (mismatched surfaces) are left out in both.

    The truth's own error: the local plane averages ~``neighbours`` points that carry the
    same sensor noise, so it adds about σ/sqrt(neighbours) (σ over-estimated by ~2% for 30);
    the motion-capture poses (about 1 mm, a fraction of a degree) add a few mm at 1–3 m; and
    the sequence's first 37 frames span 1.2 s of slow motion, so the even frames see the
    surface through nearly the same pixels: the Kinect's static per-pixel depth distortion is
    largely in the reference too, and the fit measures the frame-to-frame noise. The planes
    method keeps the static distortion in z − x, but real desk tops carry objects a few mm to
    cm high, which it counts as noise.
    """
    cKDTree = require("scipy.spatial", "TUM training pairs (octofuse.eval.sensor_models)"
                      ).cKDTree

    from octofuse.datasets.tum import TumRgbd

    if method not in ("local", "planes"):
        raise ValueError(f"method must be 'local' or 'planes', got {method!r}")
    tum = TumRgbd(folder)
    frames = list(tum)
    if len(frames) < 2:
        raise ValueError(f"{folder}: need at least two frames")
    ref = np.concatenate([_tum_cloud(f, reference_stride)[0] for f in frames[0::2]])
    extra: dict = {"reference_points": int(len(ref))}
    if method == "planes":
        rng = np.random.default_rng(seed)
        remaining, found = ref, []
        for _ in range(planes):
            if len(remaining) < 100:
                break
            normal, d, inl = _ransac_plane(remaining, rng, iterations, 0.02)
            if inl.sum() < 0.05 * len(ref):
                break
            found.append((normal, d, int(inl.sum()), float(np.std(remaining[inl] @ normal - d))))
            remaining = remaining[~inl]
        if not found:
            raise ValueError(f"{folder}: no plane found")
        extra["planes"] = [{"normal": n.tolist(), "d": d, "inliers": k, "inlier_std_m": sd}
                           for n, d, k, sd in found]
    else:
        tree = cKDTree(ref)
    parts = []
    for f in frames[1::2]:
        world, z, rays_cam = _tum_cloud(f, stride)
        o = f.pose[:3, 3]
        rays = rays_cam @ f.pose[:3, :3].T  # the depth z is the parameter along these rays
        if method == "planes":
            t_all = []
            for normal, d, _, _ in found:
                with np.errstate(divide="ignore", invalid="ignore"):
                    t = (d - o @ normal) / (rays @ normal)
                t_all.append(np.where(t > 0, t, np.inf))
            t_all = np.array(t_all)
            nearest = np.argmin(t_all, axis=0)
            x = t_all[nearest, np.arange(len(z))]
            ok = np.zeros(len(z), bool)
            for j, (normal, d, _, _) in enumerate(found):
                ok |= (nearest == j) & (np.abs(world @ normal - d) < band)
        else:
            _, idx = tree.query(world, k=neighbours)
            q = ref[idx]  # (N, k, 3)
            c = q.mean(axis=1)
            dq = q - c[:, None]
            evals, evecs = np.linalg.eigh(np.einsum("nki,nkj->nij", dq, dq) / neighbours)
            normal = evecs[:, :, 0]
            curvature = evals[:, 0] / np.maximum(evals.sum(axis=1), 1e-18)
            with np.errstate(divide="ignore", invalid="ignore"):
                x = np.sum((c - o) * normal, axis=1) / np.sum(rays * normal, axis=1)
            ok = curvature <= max_curvature
        ok &= np.isfinite(x) & (x > 0) & (np.abs(z - x) <= max_residual)
        parts.append(Samples(z[ok], x[ok], {"depth": z[ok],
                                            "pixel_radius": np.hypot(rays_cam[ok, 0], rays_cam[ok, 1])}))
    out = Samples.concatenate(parts)
    out.source = (f"TUM {Path(folder).name}: {len(frames[1::2])} odd frames (stride {stride}) "
                  f"against the {len(frames[0::2])} even frames ({method} reference)")
    out.truth = ("local planes of the even frames' points around each pixel's point"
                 if method == "local" else "the largest planes of the even frames' points")
    out.extra = extra
    return out


def laser_line_samples(scans, half_window: int = 10, max_line_rms: float = 0.02,
                       max_gap: float = 0.1, every: int = 1) -> Samples:
    """Pairs from real 2D scans: each beam's range z against the range x where its ray
    meets the line fitted (total least squares) to the ``half_window`` beams on each side of
    it, the beam itself left out.

    A beam is a pair when all 2·half_window neighbours returned, no two neighbours are
    more than ``max_gap`` apart (no depth edge), and the line's RMS residual is below
    ``max_line_rms`` (a straight wall, not a corner). The truth's own error: the line
    from n = 2·half_window noisy points predicts the middle one with σ·sqrt(1/n) (σ the
    noise; 0.22σ for n = 20), so σ is over-estimated by about sqrt(1 + 1/n) − 1 ≈ 2.5%;
    walls that are not quite straight add to it. No pose is used.
    """
    from numpy.lib.stride_tricks import sliding_window_view

    w = int(half_window)
    zs, xs, bs, gs = [], [], [], []
    for scan_index, scan in enumerate(list(scans)[::every]):
        r = np.asarray(scan.ranges, float)
        a = scan.scanner.angles
        if len(r) < 2 * w + 1:
            continue
        ok = np.isfinite(r) & (r > 0)
        p = np.stack([np.where(ok, r, 0) * np.cos(a), np.where(ok, r, 0) * np.sin(a)], -1)
        win = sliding_window_view(p, 2 * w + 1, axis=0).transpose(0, 2, 1)  # (M, 2w+1, 2)
        okw = sliding_window_view(ok, 2 * w + 1)
        keep = okw.all(axis=1)
        keep &= np.linalg.norm(np.diff(win, axis=1), axis=2).max(axis=1) <= max_gap
        q = np.concatenate([win[:, :w], win[:, w + 1:]], axis=1)  # the beam left out
        c = q.mean(axis=1)
        d = q - c[:, None]
        cov = np.einsum("mni,mnj->mij", d, d) / q.shape[1]
        evals, evecs = np.linalg.eigh(cov)
        normal = evecs[:, :, 0]
        rms = np.sqrt(np.maximum(evals[:, 0], 0))
        centre = np.arange(w, len(r) - w)
        ray = np.stack([np.cos(a[centre]), np.sin(a[centre])], -1)
        den = np.sum(ray * normal, axis=1)
        keep &= (rms <= max_line_rms) & (np.abs(den) >= 0.1)  # not grazing
        with np.errstate(divide="ignore", invalid="ignore"):
            x = np.sum(c * normal, axis=1) / den
        keep &= np.isfinite(x) & (x > 0)
        zs.append(r[centre][keep])
        xs.append(x[keep])
        bs.append(a[centre][keep])
        gs.append(np.full(int(keep.sum()), scan_index))
    z = np.concatenate(zs) if zs else np.zeros(0)
    out = Samples(z, np.concatenate(xs) if xs else np.zeros(0),
                  {"range": z.copy(), "bearing": np.concatenate(bs) if bs else np.zeros(0)},
                  group=np.concatenate(gs) if gs else np.zeros(0, np.int64))
    out.source = f"laser scans against lines of ±{w} neighbouring beams"
    out.truth = (f"the range where the beam meets the line fitted to its {2 * w} neighbours "
                 f"(itself left out); own error about σ/sqrt({2 * w})")
    out.truth_sigma = None
    return out
