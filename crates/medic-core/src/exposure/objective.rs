//! initObservation of paper Algorithm 1 (DESIGN.md §4 "Feature points"): at the state of the
//! request, one ring per (k, r) gives the feature points v, w, ordered so (v − c) × (w − c)
//! points along +d and stored as material points; the per-pair targets o* follow
//! (paper Eq. 6, 7, 9; DESIGN.md §4 "Observation").
use nalgebra::Vector3;

use super::ring::CrossSection;
use super::target::check_state;
use super::{Dissection, ExposureError, ExposureParams, MaterialPoint, RingMiss};

/// Below this |sin∠(v⃗, w⃗)| the pair's order comes from the surface normal instead of the sign
/// of ((v − c) × (w − c))·d, which has lost its meaning (a flat surface, wedge ≈ 180°).
const ORDER_MIN_SINE: f64 = 1e-9;

/// A pair is reflex when n · (v̂ + ŵ) < −this (n: the surface normal at c): the wedge, measured
/// through the air, is wider than 180° (a convex ridge).
pub const REFLEX_TOLERANCE: f64 = 1e-9;

/// The feature points of one valid pair, fixed at the request's state x₀.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairFeatures {
    /// v: first feature point, on the side such that (v − c) × (w − c) points along +d.
    pub v: MaterialPoint,
    /// w: second feature point.
    pub w: MaterialPoint,
    /// |v⃗₀|, |w⃗₀| (m) at x₀ (each equal to the ring radius up to rounding).
    pub initial_lengths: [f64; 2],
    /// θ₀ = ∠(v⃗₀, w⃗₀) (rad) at x₀.
    pub initial_angle: f64,
    /// Whether the wedge is reflex (a convex ridge, judged with the surface normal at c).
    pub reflex: bool,
}

/// One (k, r) combination: its ring centre coordinate, radius and, unless the ring missed, its
/// feature points.
#[derive(Debug, Clone, PartialEq)]
pub struct FeaturePair {
    /// Segment coordinate k ∈ [0, 1] of the centre c = D(k).
    pub k: f64,
    /// Ring radius r (m).
    pub radius: f64,
    /// The feature points, or why the ring found none.
    pub features: Result<PairFeatures, RingMiss>,
}

/// The exposure objective of one dissection request: the feature pairs (pair i =
/// k_index·|R| + r_index, radius fastest, paper Eq. 10) and the targets o* of the 4·|L|·|R|
/// values [Θᵉ, Θˢ, Λᵛ, Λʷ].
#[derive(Debug, Clone)]
pub struct ExposureObjective {
    pub(super) dissection: Dissection,
    pub(super) params: ExposureParams,
    pub(super) pairs: Vec<FeaturePair>,
    pub(super) target: Vec<f64>,
}

impl ExposureObjective {
    /// initObservation: intersects the rings with the surface at the request's state `x0` (m)
    /// and fixes the feature points in the material.
    ///
    /// # Errors
    /// [`ExposureError::InvalidParameter`] for bad `params`; [`ExposureError::InvalidState`]
    /// when `x0` does not fit the mesh; [`ExposureError::CoincidentTarget`] when the target has
    /// collapsed at `x0`. Rings that miss are not errors: their pairs are invalid with a
    /// [`RingMiss`].
    pub fn new(
        dissection: Dissection,
        x0: &[Vector3<f64>],
        params: ExposureParams,
    ) -> Result<Self, ExposureError> {
        params.validate()?;
        let mesh = dissection.mesh().clone();
        check_state(&mesh, x0)?;
        let [q1, q2] = dissection.points_unchecked(x0);
        let length = (q2 - q1).norm();
        if length < super::target::MIN_TARGET_LENGTH {
            return Err(ExposureError::CoincidentTarget {
                length,
                minimum: super::target::MIN_TARGET_LENGTH,
            });
        }
        let d = (q2 - q1) / length;
        let mut pairs = Vec::with_capacity(params.n_pairs());
        for &k in &params.ks {
            let c = q1 + (q2 - q1) * k;
            let section = CrossSection::new(&mesh, x0, &c, &d);
            for &radius in &params.radii {
                let features = section
                    .ring(&mesh, x0, &c, radius)
                    .map(|ring| order_pair(ring.forward, ring.backward, &ring.normal, &c, &d, x0));
                pairs.push(FeaturePair {
                    k,
                    radius,
                    features,
                });
            }
        }
        let n = pairs.len();
        let mut target = vec![0.0; 4 * n];
        for (i, pair) in pairs.iter().enumerate() {
            target[i] = match &pair.features {
                Ok(f) => (f.initial_angle + params.wedge_increase)
                    .min(params.wedge_max)
                    .cos(),
                Err(_) => f64::NAN,
            };
            target[n + i] = 1.0;
            target[2 * n + i] = params.stretch_gamma;
            target[3 * n + i] = params.stretch_gamma;
        }
        Ok(Self {
            dissection,
            params,
            pairs,
            target,
        })
    }

    /// The dissection target.
    pub fn dissection(&self) -> &Dissection {
        &self.dissection
    }

    /// The parameters.
    pub fn params(&self) -> &ExposureParams {
        &self.params
    }

    /// The feature pairs, pair i = k_index·|R| + r_index.
    pub fn pairs(&self) -> &[FeaturePair] {
        &self.pairs
    }

    /// Number of pairs |L|·|R|.
    pub fn n_pairs(&self) -> usize {
        self.pairs.len()
    }

    /// Number of values 4·|L|·|R|.
    pub fn n_values(&self) -> usize {
        4 * self.pairs.len()
    }

    /// o* (dimensionless), in the order of the values: wedge cos(min(θ₀ + Δθ, θ_max)) per pair
    /// (NaN for a pair whose ring missed), shear 1, stretch γ, γ.
    pub fn target(&self) -> &[f64] {
        &self.target
    }
}

/// Orders the two crossings so ((v − c) × (w − c))·d > 0 (falling back to v − w along n × d
/// when the cross product has no direction) and records the initial lengths, angle and
/// whether the wedge is reflex.
fn order_pair(
    forward: MaterialPoint,
    backward: MaterialPoint,
    normal: &Vector3<f64>,
    c: &Vector3<f64>,
    d: &Vector3<f64>,
    x0: &[Vector3<f64>],
) -> PairFeatures {
    let (mut v, mut w) = (forward, backward);
    let (a, b) = (v.position(x0) - c, w.position(x0) - c);
    let scale = a.norm() * b.norm();
    let along = a.cross(&b).dot(d);
    let swap = if along.abs() > ORDER_MIN_SINE * scale {
        along < 0.0
    } else {
        (a - b).dot(&normal.cross(d)) < 0.0
    };
    if swap {
        std::mem::swap(&mut v, &mut w);
    }
    let (a, b) = (v.position(x0) - c, w.position(x0) - c);
    let (la, lb) = (a.norm(), b.norm());
    let cosine = (a.dot(&b) / (la * lb)).clamp(-1.0, 1.0);
    let bisector = a / la + b / lb;
    PairFeatures {
        v,
        w,
        initial_lengths: [la, lb],
        initial_angle: cosine.acos(),
        reflex: normal.dot(&bisector) < -REFLEX_TOLERANCE,
    }
}
