"""Motion codes: the discrete motion variable ``m`` of the method (DESIGN.md, step 4).

Every frame becomes a vector of joint positions and velocities expressed in the body's own
floor frame (root-relative, heading-aligned, unit-free), the vectors are standardised,
reduced by PCA and vector-quantised by k-means. The code of a frame is the index of its
nearest k-means centre.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kinesics.errors import KinesicsError, NotFittedError, SkeletonMismatchError
from kinesics.learn._state import params_array, read_params
from kinesics.motion import quat
from kinesics.motion.motion import Motion

_SCALINGS = ("block", "dim")
_ALGORITHMS = ("kmeans", "minibatch")
_FORMAT = 1


def heading(rotations: np.ndarray) -> np.ndarray:
    """Heading (yaw about the world Y axis) of global rotations, as unit quaternions.

    Parameters
    ----------
    rotations : ndarray, shape (..., 4)
        Global unit quaternions ``(w, x, y, z)``.

    Returns
    -------
    ndarray, shape (..., 4)
        The twist of each rotation about Y, ``normalize(w, 0, y, 0)``. Rotating a whole motion
        about Y by ``R`` turns the heading ``h`` into ``R h`` exactly (whatever the swing), so
        ``conj(h)`` undoes any turn of the figure on the floor. A rotation with ``w = y = 0``
        (upside down) has no defined heading and gets the identity.
    """
    q = np.asarray(rotations, dtype=float)
    h = np.zeros(q.shape)
    h[..., 0] = q[..., 0]
    h[..., 2] = q[..., 2]
    return quat.normalize(h)


def motion_features(motion: Motion) -> np.ndarray:
    """Per-frame body features: positions and velocities in the body's floor frame.

    Parameters
    ----------
    motion : Motion
        ``F`` frames of ``J`` joints.

    Returns
    -------
    ndarray, shape (F, 6 J)
        Columns ``[0, 3J)``: global joint positions minus the root's floor position (its X and
        Z; the height is kept), rotated by the inverse of the root's heading, divided by
        ``motion.skeleton.size()``: unit-free, independent of where the figure stands and which
        way it faces. Columns ``[3J, 6J)``: the global joint velocities (central differences,
        per second) rotated by the same inverse heading and divided by the same size, in
        "figure sizes per second". A single frame has zero velocity.
    """
    pos, rot = motion.forward_kinematics()
    F, J = pos.shape[:2]
    size = motion.skeleton.size()
    h_inv = quat.conj(heading(rot[:, 0]))[:, None, :]  # (F, 1, 4)
    floor = pos[:, 0, :].copy()
    floor[:, 1] = 0.0
    local = quat.rotate(h_inv, pos - floor[:, None, :]) / size
    if F >= 2:
        vel = np.gradient(pos, axis=0) * motion.fps
    else:
        vel = np.zeros_like(pos)
    vel = quat.rotate(h_inv, vel) / size
    return np.concatenate((local.reshape(F, 3 * J), vel.reshape(F, 3 * J)), axis=1)


class MotionCodes:
    """PCA + k-means vector quantiser of motion frames.

    Parameters
    ----------
    n_codes : int
        Number of codes (k-means centres), 100 in the paper.
    n_components : float or int
        PCA size: a float in (0, 1) keeps the fewest components explaining that share of the
        variance of the standardised features; an int keeps that many.
    velocity_weight : float
        Relative weight of the velocity block against the position block (see ``scaling``).
    scaling : {"block", "dim"}
        How features are standardised before PCA. ``"block"`` (default): every column is
        centred, then the position block is divided by its RMS (over all its columns) and the
        velocity block by its RMS, times ``1 / velocity_weight``; both blocks then carry the same
        total variance (times ``velocity_weight**2``), whatever the capture's unit or tempo,
        and quiet joints are not inflated to the size of busy ones. It is the same as scaling
        velocities by a time constant ``velocity_time_s_`` = RMS(position) / RMS(velocity)
        seconds, which is reported. ``"dim"``: every column to unit variance (constant columns
        are left unscaled).
    algorithm : {"kmeans", "minibatch"}
        :class:`sklearn.cluster.KMeans` (Lloyd) or :class:`sklearn.cluster.MiniBatchKMeans`.
    n_init : int
        k-means restarts (the best inertia is kept). 1 by default: on 60k frames of idle motion
        a second restart lowered the inertia by under 1 % and doubled the time.
    max_iter : int
        k-means iteration limit.
    max_fit_frames : int or None
        If set and the data has more frames, k-means is fitted on an evenly strided subset of
        at most this many frames (PCA always sees all frames); ``labels_`` still covers all.
    seed : int
        Seed of k-means (its only random choice); same seed, same codes.
    smooth_s : float
        Beyond the paper: average the per-frame features over a centred window of this many
        seconds (inside each take) before coding them, so that the codes describe the slowly
        varying body state (a posture held for seconds) rather than momentary movement. 0
        (default): the paper's per-frame codes.

    Attributes
    ----------
    feature_mean_, feature_scale_ : ndarray, shape (6 J,)
        Standardisation: ``z = (x - feature_mean_) / feature_scale_``.
    components_ : ndarray, shape (n_components_, 6 J)
        PCA axes; ``y = (z - pca_mean_) @ components_.T``.
    pca_mean_ : ndarray, shape (6 J,)
    n_components_ : int
        Number of PCA components kept.
    explained_variance_ratio_ : ndarray, shape (n_components_,)
    cluster_centers_ : ndarray, shape (n_codes, n_components_)
    labels_ : ndarray of int64, shape (sum of frames,)
        Code of every fitted frame, motions concatenated in the order given.
    velocity_time_s_ : float
        The time constant equivalent to the block scaling (seconds).
    joint_names_ : tuple of str
        Joint names of the fitted skeleton; :meth:`transform` refuses other skeletons.
    """

    def __init__(self, n_codes: int = 100, n_components: float | int = 0.95, *,
                 velocity_weight: float = 1.0, scaling: str = "block",
                 algorithm: str = "kmeans", n_init: int = 1, max_iter: int = 300,
                 max_fit_frames: int | None = None, seed: int = 0, smooth_s: float = 0.0):
        self.n_codes = n_codes
        self.smooth_s = smooth_s
        self.n_components = n_components
        self.velocity_weight = velocity_weight
        self.scaling = scaling
        self.algorithm = algorithm
        self.n_init = n_init
        self.max_iter = max_iter
        self.max_fit_frames = max_fit_frames
        self.seed = seed

    # ------------------------------------------------------------------ parameters
    def get_params(self) -> dict:
        """The constructor parameters as a dict (JSON-serialisable)."""
        return {"n_codes": self.n_codes, "n_components": self.n_components,
                "velocity_weight": self.velocity_weight, "scaling": self.scaling,
                "algorithm": self.algorithm, "n_init": self.n_init, "max_iter": self.max_iter,
                "max_fit_frames": self.max_fit_frames, "seed": self.seed,
                "smooth_s": self.smooth_s}

    def _check_params(self) -> None:
        if not isinstance(self.n_codes, int | np.integer) or self.n_codes < 1:
            raise KinesicsError(f"n_codes must be a positive integer, got {self.n_codes!r}")
        nc = self.n_components
        if isinstance(nc, float):
            if not 0.0 < nc < 1.0:
                raise KinesicsError(
                    f"n_components as a float is a share of variance in (0, 1), got {nc!r}")
        elif not isinstance(nc, int | np.integer) or nc < 1:
            raise KinesicsError(
                f"n_components must be a float in (0, 1) or a positive integer, got {nc!r}")
        if self.scaling not in _SCALINGS:
            raise KinesicsError(f"scaling must be one of {_SCALINGS}, got {self.scaling!r}")
        if self.algorithm not in _ALGORITHMS:
            raise KinesicsError(f"algorithm must be one of {_ALGORITHMS}, got {self.algorithm!r}")
        if not (np.isfinite(self.velocity_weight) and self.velocity_weight >= 0):
            raise KinesicsError(
                f"velocity_weight must be a nonnegative number, got {self.velocity_weight!r}")
        if not (np.isfinite(self.smooth_s) and self.smooth_s >= 0):
            raise KinesicsError(f"smooth_s must be a nonnegative number, got {self.smooth_s!r}")
        if self.max_fit_frames is not None and self.max_fit_frames < self.n_codes:
            raise KinesicsError(f"max_fit_frames ({self.max_fit_frames}) must be at least "
                                f"n_codes ({self.n_codes})")

    # ------------------------------------------------------------------ fitting
    def _features(self, motions: Sequence[Motion]) -> np.ndarray:
        if isinstance(motions, Motion):
            motions = [motions]
        if len(motions) == 0:
            raise KinesicsError("MotionCodes.fit needs at least one motion")
        first = motions[0].skeleton
        for i, m in enumerate(motions[1:], start=1):
            first.check_same_topology(m.skeleton, f"motion 0 and motion {i}")
        return np.concatenate([self._smooth(motion_features(m), m.fps) for m in motions],
                              axis=0)

    def _smooth(self, X: np.ndarray, fps: float) -> np.ndarray:
        """Centred moving average over ``smooth_s`` (edges: the window shrinks)."""
        w = int(round(float(getattr(self, "smooth_s", 0.0)) * fps))
        if w <= 1 or len(X) < 2:
            return X
        from scipy.ndimage import uniform_filter1d

        return uniform_filter1d(X, size=min(w, len(X)), axis=0, mode="nearest")

    def fit(self, motions: Sequence[Motion]) -> MotionCodes:
        """Learn the standardisation, PCA and k-means centres from the frames of ``motions``.

        Parameters
        ----------
        motions : sequence of Motion
            Takes of one skeleton topology (a single Motion is accepted too). Velocities are
            computed inside each take, never across the join of two takes.

        Returns
        -------
        self
        """
        from sklearn.cluster import KMeans, MiniBatchKMeans
        from sklearn.decomposition import PCA

        self._check_params()
        if isinstance(motions, Motion):
            motions = [motions]
        X = self._features(motions)
        n, D = X.shape
        if n < self.n_codes:
            raise KinesicsError(f"{n} frames cannot make {self.n_codes} motion codes; use fewer "
                                "codes (n_codes) or more motion")
        mean = X.mean(axis=0)
        Xc = X - mean
        half = D // 2
        var = Xc.var(axis=0)
        if self.scaling == "block":
            rms_p = float(np.sqrt(var[:half].mean()))
            rms_v = float(np.sqrt(var[half:].mean()))
            rms_p = rms_p if rms_p > 0 else 1.0
            rms_v = rms_v if rms_v > 0 else 1.0
            w = float(self.velocity_weight)
            scale = np.concatenate((np.full(half, rms_p),
                                    np.full(D - half, rms_v / w if w > 0 else np.inf)))
            self.velocity_time_s_ = rms_p / rms_v
        else:
            sd = np.sqrt(var)
            scale = np.where(sd > 1e-12 * max(float(sd.max()), 1e-300), sd, 1.0)
            if self.velocity_weight > 0:
                scale[half:] /= self.velocity_weight
            else:
                scale[half:] = np.inf
            self.velocity_time_s_ = float("nan")
        Z = Xc / scale
        nc = self.n_components
        if isinstance(nc, int | np.integer):
            nc = int(min(nc, n, D))
        pca = PCA(n_components=nc, svd_solver="covariance_eigh" if n > D else "full")
        pca.fit(Z)
        self.feature_mean_ = mean
        self.feature_scale_ = scale
        self.pca_mean_ = np.asarray(pca.mean_, dtype=float)
        self.components_ = np.asarray(pca.components_, dtype=float)
        self.explained_variance_ratio_ = np.asarray(pca.explained_variance_ratio_, dtype=float)
        Y = (Z - self.pca_mean_) @ np.ascontiguousarray(self.components_.T)
        Yfit = Y
        if self.max_fit_frames is not None and n > self.max_fit_frames:
            step = n / self.max_fit_frames
            Yfit = Y[np.floor(np.arange(self.max_fit_frames) * step).astype(np.int64)]
        if self.algorithm == "kmeans":
            km = KMeans(n_clusters=self.n_codes, n_init=self.n_init, max_iter=self.max_iter,
                        random_state=self.seed)
        else:
            km = MiniBatchKMeans(n_clusters=self.n_codes, n_init=self.n_init,
                                 max_iter=self.max_iter, batch_size=4096,
                                 random_state=self.seed)
        km.fit(Yfit)
        self.cluster_centers_ = np.asarray(km.cluster_centers_, dtype=float)
        self.joint_names_ = tuple(motions[0].skeleton.names)
        self.n_components_ = int(self.components_.shape[0])
        self.labels_ = self._nearest(Y)
        return self

    def fit_transform(self, motions: Sequence[Motion]) -> np.ndarray:
        """Fit, then return ``labels_`` (codes of all fitted frames, concatenated)."""
        return self.fit(motions).labels_

    # ------------------------------------------------------------------ use
    def _check_fitted(self) -> None:
        if not hasattr(self, "cluster_centers_"):
            raise NotFittedError("this MotionCodes is not fitted yet: call fit(motions) first "
                                 "(or build it with MotionCodes.from_arrays)")

    def _nearest(self, Y: np.ndarray, block: int = 16384) -> np.ndarray:
        C = self.cluster_centers_
        Ct = np.ascontiguousarray(C.T)
        cn = (C * C).sum(axis=1)
        out = np.empty(Y.shape[0], dtype=np.int64)
        for a in range(0, Y.shape[0], block):
            d = cn - 2.0 * (Y[a:a + block] @ Ct)  # ||y||^2 is common to all centres
            out[a:a + block] = np.argmin(d, axis=1)
        return out

    def project(self, motion: Motion) -> np.ndarray:
        """PCA coordinates ``(F, n_components_)`` of the frames of ``motion``."""
        self._check_fitted()
        names = tuple(motion.skeleton.names)
        if names != self.joint_names_:
            raise SkeletonMismatchError(
                f"motion's skeleton has joints {names[:4]}... ({len(names)}), but these codes were "
                f"fitted on {self.joint_names_[:4]}... ({len(self.joint_names_)}); use a motion "
                "of the fitted skeleton")
        X = self._smooth(motion_features(motion), motion.fps)
        Z = (X - self.feature_mean_) / self.feature_scale_
        return (Z - self.pca_mean_) @ np.ascontiguousarray(self.components_.T)

    def transform(self, motion: Motion) -> np.ndarray:
        """Code of every frame of ``motion``, shape ``(F,)`` int64 in ``[0, n_codes)``."""
        return self._nearest(self.project(motion))

    # ------------------------------------------------------------------ saving
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The learned state as plain arrays (no objects; for ``fileio.save_archive``)."""
        self._check_fitted()
        return {
            "params": params_array(_FORMAT, {**self.get_params(),
                                             "n_components": _jsonable(self.n_components)}),
            "joint_names": np.array(self.joint_names_, dtype=str),
            "feature_mean": self.feature_mean_.copy(),
            "feature_scale": self.feature_scale_.copy(),
            "pca_mean": self.pca_mean_.copy(),
            "components": self.components_.copy(),
            "explained_variance_ratio": self.explained_variance_ratio_.copy(),
            "cluster_centers": self.cluster_centers_.copy(),
            "labels": self.labels_.copy(),
            "velocity_time_s": np.array(self.velocity_time_s_),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> MotionCodes:
        """Rebuild fitted codes from :meth:`to_arrays` output (transforms identically)."""
        params = read_params(arrays, ["joint_names", "feature_mean", "feature_scale",
                                      "pca_mean", "components", "cluster_centers"],
                             _FORMAT, "motion-code")
        self = cls(**params)
        self.joint_names_ = tuple(str(n) for n in np.asarray(arrays["joint_names"]).reshape(-1))
        self.feature_mean_ = np.asarray(arrays["feature_mean"], dtype=float)
        self.feature_scale_ = np.asarray(arrays["feature_scale"], dtype=float)
        self.pca_mean_ = np.asarray(arrays["pca_mean"], dtype=float)
        self.components_ = np.asarray(arrays["components"], dtype=float)
        self.cluster_centers_ = np.asarray(arrays["cluster_centers"], dtype=float)
        D = 6 * len(self.joint_names_)
        if (self.feature_mean_.shape != (D,) or self.feature_scale_.shape != (D,)
                or self.components_.ndim != 2 or self.components_.shape[1] != D
                or self.cluster_centers_.shape[1:] != self.components_.shape[:1]):
            raise KinesicsError("motion-code arrays have inconsistent shapes")
        self.explained_variance_ratio_ = np.asarray(
            arrays.get("explained_variance_ratio", np.zeros(self.components_.shape[0])),
            dtype=float)
        self.labels_ = np.asarray(arrays.get("labels", np.zeros(0)), dtype=np.int64)
        self.velocity_time_s_ = float(arrays.get("velocity_time_s", np.nan))
        self.n_components_ = int(self.components_.shape[0])
        return self


def _jsonable(x: float | int) -> float | int:
    return int(x) if isinstance(x, int | np.integer) else float(x)


class ResponseAxis:
    """The direction of body motion that the voice predicts best, and codes along it.

    Beyond the paper. Whole-body motion codes mostly describe what a listener does anyway
    (weight shifts, arm and head fidgets); the part that answers the voice (leaning in,
    slumping) is one direction among many, and thresholds that tell most about all the codes
    need not cut the voice where that answer changes. This finds it from the data: the slow
    pose (motion-code PCA coordinates, averaged over ``smooth_s``) is predicted from the voice
    features ``lag_s`` earlier by ridge regression; the first principal direction of the
    prediction is the *response axis*; each frame's pose projected on it is its response, cut
    into ``n_bins`` equally populated bins: the response codes. The quantizer then chooses
    voice thresholds by their information about these codes.

    Parameters
    ----------
    n_bins : int
    smooth_s : float
        Centred moving average of the pose before projecting (seconds).
    lag_s : float
        The voice features are taken this long before the pose they predict.
    ridge : float
        Ridge penalty, relative to the number of frames (features standardised).

    Attributes
    ----------
    axis_ : ndarray, shape (n_components,)
        Unit direction in the motion codes' PCA space.
    edges_ : ndarray, shape (n_bins - 1,)
        Bin edges of the response.
    labels_ : ndarray of int64, shape (T,)
        Response code of every fitted frame.
    r2_ : float
        Share of the response's variance the voice predicts (in sample).
    """

    def __init__(self, n_bins: int = 8, smooth_s: float = 1.0, lag_s: float = 0.5,
                 ridge: float = 1.0, bins: str = "quantile"):
        self.n_bins = n_bins
        self.bins = bins
        self.smooth_s = smooth_s
        self.lag_s = lag_s
        self.ridge = ridge

    def _pose(self, codes: MotionCodes, motion: Motion) -> np.ndarray:
        from scipy.ndimage import uniform_filter1d

        Y = codes.project(motion)
        w = int(round(self.smooth_s * motion.fps))
        if w > 1 and len(Y) > 1:
            Y = uniform_filter1d(Y, size=min(w, len(Y)), axis=0, mode="nearest")
        return Y

    def fit(self, codes: MotionCodes, motions: Sequence[Motion],
            features: Sequence[np.ndarray]) -> ResponseAxis:
        """Fit on takes (``features[k]`` rows aligned with ``motions[k]``'s frames)."""
        if not motions or len(motions) != len(features):
            raise KinesicsError("ResponseAxis.fit needs one feature array per motion")
        Ys, Xs = [], []
        for m, x in zip(motions, features, strict=True):
            x = np.asarray(x, dtype=float)
            if len(x) != m.n_frames:
                raise KinesicsError(f"features have {len(x)} rows for {m.n_frames} frames")
            L = min(int(round(self.lag_s * m.fps)), max(m.n_frames - 1, 0))
            Ys.append(self._pose(codes, m)[L:])
            Xs.append(x[:len(x) - L])
        Y = np.concatenate(Ys)
        X = np.concatenate(Xs)
        mu_x, sd_x = X.mean(axis=0), X.std(axis=0)
        sd_x = np.where(sd_x > 1e-12, sd_x, 1.0)
        Xs_ = (X - mu_x) / sd_x
        mu_y = Y.mean(axis=0)
        Yc = Y - mu_y
        n, d = Xs_.shape
        A = Xs_.T @ Xs_ + self.ridge * n * np.eye(d) / max(d, 1)
        B = np.linalg.solve(A, Xs_.T @ Yc)
        Yhat = Xs_ @ B
        _, sv, vt = np.linalg.svd(Yhat, full_matrices=False)
        axis = vt[0]
        r_hat = Yhat @ axis
        r = Yc @ axis
        # orientation: the voice's sign (cosmetic); the covariance's sign is the
        # correlation's, and a constant voice (silent audio) has none to warn about
        if float((r_hat - r_hat.mean()) @ (r - r.mean())) < 0:
            axis = -axis
            r = -r
        self.axis_ = axis
        self.pose_mean_ = mu_y
        self.r2_ = float(1.0 - np.var(r - (Yhat @ axis) * np.sign(
            np.dot(Yhat @ axis, r) or 1.0)) / max(np.var(r), 1e-300))
        # codes of every frame (all frames of every take, lag only for the fit)
        rr = np.concatenate([(self._pose(codes, m) - mu_y) @ axis for m in motions])
        if self.bins == "kmeans":  # natural groups of the response (1-D k-means)
            from sklearn.cluster import KMeans

            km = KMeans(n_clusters=int(self.n_bins), n_init=4, random_state=0)
            km.fit(rr[:: max(1, len(rr) // 20000), None])
            c = np.sort(km.cluster_centers_[:, 0])
            self.edges_ = 0.5 * (c[1:] + c[:-1])
        else:
            q = np.linspace(0, 1, int(self.n_bins) + 1)[1:-1]
            self.edges_ = np.unique(np.quantile(rr, q))
        self.labels_ = np.searchsorted(self.edges_, rr, side="right").astype(np.int64)
        return self

    def response(self, codes: MotionCodes, motion: Motion) -> np.ndarray:
        """Each frame's response (pose projected on the axis), shape ``(F,)``."""
        return (self._pose(codes, motion) - self.pose_mean_) @ self.axis_
