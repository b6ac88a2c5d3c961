"""A pure-NumPy peer of the exposure objective's per-call work, for `medic bench`.

It mirrors ``medic_core::exposure`` (``observation.rs``, ``jacobian.rs``; DESIGN.md §4
"Dissection target", "Feature points", "Observation O(x)"; paper §IV-A, Eq. 2, 4–10) for the
feature points that an :class:`medic.ExposureObjective` fixed in the material at its request
(initObservation, which stays ours: only what is repeated per control step is re-implemented):

* the material points, each Σ_j b_j x_{f_j}: the target ends q₁, q₂ (Eq. 5), D(k) = q₁ + k e with
  e = q₂ − q₁, d = e/|e|, and the feature points v, w of every pair;
* O(x) (Eq. 10), 4P values [Θᵉ (P), Θˢ (P), Λᵛ (P), Λʷ (P)] with pair i = k_index·|R| + r_index
  and v⃗ = v − D(k), w⃗ = w − D(k): wedge Θᵉ = cos∠(v⃗, w⃗) (Eq. 6), shear
  Θˢ = cos∠(v⃗ × w⃗, d) (Eq. 7), stretch Λᵛ = |v⃗|/|v⃗₀|, Λʷ = |w⃗|/|w⃗₀| (Eq. 8);
* the validity as ours decides it: a pair is invalid where its ring missed at the request,
  where |e| < ``MIN_TARGET_LENGTH``, where |v⃗| < ``COLLAPSE_RATIO``·|v⃗₀| (or w), or where a value
  is not finite; its shear row alone is masked where |v̂ × ŵ| < ``SHEAR_MIN_SINE``;
* the error 𝓔 = o* − O (Eq. 2), 0 where not valid, with o* = [cos(min(θ₀ + Δθ, θ_max)), 1, γ, γ]
  (Eq. 6, 7, 9) recomputed from the request's θ₀;
* J_O = ∂O/∂x (Eq. 4), analytic, dense (4P, 3N) like ``ExposureObjective.jacobian``: per row the
  gradients with respect to v⃗, w⃗ and e, carried to v, w, q₁, q₂ through c = (1 − k) q₁ + k q₂ and
  scattered to the vertices of their faces with the barycentric weights (column
  3·vertex + axis, 1/m). As ours, rows that are not valid are zero.

Everything is vectorised over the pairs; nothing loops in Python per call.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

import medic

# The thresholds of ``medic_core::exposure`` (not exposed to Python; keep in step with the core).
MIN_TARGET_LENGTH = 1e-6
"""Shortest target |q₂ − q₁| (m) at which the pairs are observed (``target.rs``)."""
COLLAPSE_RATIO = 1e-6
"""A pair is invalid where |v⃗| < this·|v⃗₀| or |w⃗| < this·|w⃗₀| (``observation.rs``)."""
SHEAR_MIN_SINE = 1e-2
"""The shear row is masked where |v̂ × ŵ| < this (``observation.rs``)."""

_NEXT = np.array([1, 2, 0])
_PREVIOUS = np.array([2, 0, 1])

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a × b of (..., 3) arrays."""
    return a[..., _NEXT] * b[..., _PREVIOUS] - a[..., _PREVIOUS] * b[..., _NEXT]


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a · b of (..., 3) arrays, summed in axis order as the core does."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _norm(a: FloatArray) -> FloatArray:
    """Row-wise |a| of (..., 3) arrays."""
    return np.sqrt(_dot(a, a))


class NumpyObjective:
    """The per-call part of an :class:`medic.ExposureObjective` in NumPy: ``observe``,
    ``error`` and ``jacobian`` at a state x (N, 3) m, for the feature points, targets and
    parameters that ``objective`` fixed at its request (read once, here, from its public
    properties)."""

    def __init__(self, objective: medic.ExposureObjective) -> None:
        dissection = objective.dissection
        mesh = dissection.mesh
        faces = np.asarray(mesh.surface_faces, dtype=np.int64)
        n = objective.n_pairs
        ks = np.asarray(objective.ks, dtype=np.float64)
        radii = objective.radii
        if ks.size * len(radii) != n:
            raise ValueError(f"{ks.size} ks x {len(radii)} radii != {n} pairs")
        self.n_pairs: int = n
        self.n_vertices: int = mesh.n_vertices
        self.pair_valid: BoolArray = np.asarray(objective.valid, dtype=bool).copy()
        """Whether each pair's ring found its feature points at the request (P,)."""
        has = self.pair_valid
        self.k: FloatArray = np.repeat(ks, len(radii))
        """Segment coordinate of each pair's centre D(k) (P,), radius fastest."""

        # Material points [q1, q2, v_0 .. v_{P-1}, w_0 .. w_{P-1}]: vertex ids and weights.
        feature_faces = np.where(has[:, None], objective.feature_faces, 0)
        feature_weights = np.where(has[:, None, None], objective.feature_barycentric, 0.0)
        point_faces = np.concatenate(
            [dissection.faces, feature_faces[:, 0], feature_faces[:, 1]]
        ).astype(np.int64)
        self._vertices: NDArray[np.int64] = faces[point_faces]
        self._weights: FloatArray = np.concatenate(
            [dissection.barycentric, feature_weights[:, 0], feature_weights[:, 1]]
        )

        initial = np.asarray(objective.initial_lengths, dtype=np.float64)
        self.initial_lengths: FloatArray = np.where(has[:, None], initial, 1.0)
        """|v⃗₀|, |w⃗₀| (P, 2) m at the request (1 where the ring missed)."""
        wedge = np.minimum(
            np.radians(objective.initial_wedge_deg) + np.radians(objective.wedge_increase_deg),
            np.radians(objective.wedge_max_deg),
        )
        gamma = np.full(n, objective.stretch_gamma)
        self.target: FloatArray = np.concatenate([np.cos(wedge), np.ones(n), gamma, gamma])
        """o* (4P,): cos(min(θ₀ + Δθ, θ_max)) (NaN where the ring missed), 1, γ, γ."""

        # J_O scatter pattern, fixed: row g·P + i, handles (v, w, q1, q2) of pair i, the three
        # vertices of each handle's face, three axes. Duplicate entries are summed once into
        # their unique dense positions.
        pairs = np.arange(n)
        handles = np.stack([2 + pairs, 2 + n + pairs, np.zeros_like(pairs), np.ones_like(pairs)], 1)
        handles = np.tile(handles, (4, 1))  # (4P, 4)
        self._row_weights: FloatArray = self._weights[handles]  # (4P, 4, 3)
        columns = 3 * self._vertices[handles][..., None] + np.arange(3)  # (4P, 4, 3, 3)
        flat = np.arange(4 * n)[:, None, None, None] * (3 * self.n_vertices) + columns
        self._positions, self._slots = np.unique(flat.ravel(), return_inverse=True)

    # --- per call ---

    def _check(self, x: ArrayLike) -> FloatArray:
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (self.n_vertices, 3):
            raise ValueError(f"x has shape {x.shape}, expected ({self.n_vertices}, 3)")
        if not np.isfinite(x).all():
            raise ValueError("x has a non-finite coordinate")
        return x

    def _geometry(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """e = q₂ − q₁ (P, 3), v⃗ = v − D(k) and w⃗ = w − D(k) (P, 3) m."""
        p = self._weights[:, 0, None] * x[self._vertices[:, 0]]
        p += self._weights[:, 1, None] * x[self._vertices[:, 1]]
        p += self._weights[:, 2, None] * x[self._vertices[:, 2]]
        n = self.n_pairs
        q1, e = p[0], p[1] - p[0]
        c = q1 + self.k[:, None] * e
        return np.broadcast_to(e, (n, 3)), p[2 : 2 + n] - c, p[2 + n :] - c

    def _pair_masks(
        self, e: FloatArray, a: FloatArray, b: FloatArray
    ) -> tuple[BoolArray, BoolArray, FloatArray, FloatArray, FloatArray]:
        """Pairs observable at the state (ring found, not collapsed), shear rows unmasked among
        them, |e|, |v⃗|, |w⃗|."""
        le = _norm(e[0])
        la, lb = _norm(a), _norm(b)
        ok = (
            self.pair_valid
            & (le >= MIN_TARGET_LENGTH)
            & (la >= COLLAPSE_RATIO * self.initial_lengths[:, 0])
            & (lb >= COLLAPSE_RATIO * self.initial_lengths[:, 1])
        )
        sine = _norm(_cross(a / la[:, None], b / lb[:, None]))
        shear = ok & ~(sine < SHEAR_MIN_SINE)
        return ok, shear, np.full(self.n_pairs, le), la, lb

    def observe(self, x: ArrayLike) -> tuple[FloatArray, BoolArray]:
        """O(x): the values (4P,) [Θᵉ, Θˢ, Λᵛ, Λʷ] (dimensionless; 0 where not valid) and
        their validity (4P,), as ``ExposureObjective.observe(x).values`` / ``.valid``."""
        x = self._check(x)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            e, a, b = self._geometry(x)
            ok, shear, le, la, lb = self._pair_masks(e, a, b)
            cosine = np.clip(_dot(a, b) / (la * lb), -1.0, 1.0)
            u = _cross(a, b)
            d = e / le[:, None]
            shear_value = np.clip(_dot(u, d) / _norm(u), -1.0, 1.0)
            shear_value = np.where(shear, shear_value, 0.0)
            values = np.concatenate(
                [
                    cosine,
                    shear_value,
                    la / self.initial_lengths[:, 0],
                    lb / self.initial_lengths[:, 1],
                ]
            )
        n = self.n_pairs
        groups = values.reshape(4, n)
        ok &= np.isfinite(groups).all(axis=0)
        valid = np.concatenate([ok, ok & shear, ok, ok])
        values[~valid] = 0.0
        return values, valid

    def error(self, x: ArrayLike) -> FloatArray:
        """𝓔 = o* − O(x) (4P,), 0 where a value is not valid (``ExposureObjective.error``)."""
        values, valid = self.observe(x)
        return np.where(valid, self.target - values, 0.0)

    def jacobian(self, x: ArrayLike) -> FloatArray:
        """J_O = ∂O/∂x (4P, 3N) dense, 1/m, column 3·vertex + axis; rows not valid are zero
        (``ExposureObjective.jacobian``). As ours, validity here is the pair's state (ring
        found, not collapsed) and the shear mask, without the finiteness check of ``observe``."""
        x = self._check(x)
        n = self.n_pairs
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            e, a, b = self._geometry(x)
            ok, shear, le, la, lb = self._pair_masks(e, a, b)
            ah, bh = a / la[:, None], b / lb[:, None]
            cosine = _dot(ah, bh)[:, None]
            u = _cross(a, b)
            lu = _norm(u)[:, None]
            uh = u / lu
            d = e / le[:, None]
            s = _dot(uh, d)[:, None]
            gu = (d - uh * s) / lu
            # grads[g, i, h]: ∂(row g·P + i)/∂(handle h), handles (v, w, q1, q2); ∂/∂v⃗ and
            # ∂/∂w⃗ first, then through c = (1 − k) q₁ + k q₂; only the shear depends on e.
            grads = np.zeros((4, n, 4, 3))
            grads[0, :, 0] = (bh - ah * cosine) / la[:, None]
            grads[0, :, 1] = (ah - bh * cosine) / lb[:, None]
            grads[1, :, 0] = _cross(b, gu)
            grads[1, :, 1] = _cross(gu, a)
            grads[2, :, 0] = ah / self.initial_lengths[:, :1]
            grads[3, :, 1] = bh / self.initial_lengths[:, 1:]
            gc = -(grads[:, :, 0] + grads[:, :, 1])
            k = self.k[None, :, None]
            grads[:, :, 2] = gc * (1.0 - k)
            grads[:, :, 3] = gc * k
            ge = (uh - d * s) / le[:, None]
            grads[1, :, 2] -= ge
            grads[1, :, 3] += ge
        rows = np.stack([ok, shear, ok, ok])
        grads[~rows] = 0.0
        grads = grads.reshape(4 * n, 4, 1, 3)
        entries = self._row_weights[..., None] * grads  # (4P, 4, 3 vertices, 3 axes)
        sums = np.bincount(self._slots, weights=entries.ravel(), minlength=self._positions.size)
        jacobian = np.zeros(4 * n * 3 * self.n_vertices)
        jacobian[self._positions] = sums
        return jacobian.reshape(4 * n, 3 * self.n_vertices)
