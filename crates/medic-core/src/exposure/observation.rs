//! The observation O(x) of paper Eq. 10 (DESIGN.md §4 "Observation") and the error 𝓔 = o* − O
//! (Eq. 2, 6, 7, 9). With v⃗ = v − D(k), w⃗ = w − D(k) at state x:
//! wedge Θᵉ = cos∠(v⃗, w⃗) (Eq. 6), shear Θˢ = cos∠(v⃗ × w⃗, d) (Eq. 7), stretch
//! Λᵛ = |v⃗|/|v⃗₀|, Λʷ = |w⃗|/|w⃗₀| (Eq. 8, relative to the request's state). Values are laid out
//! [Θᵉ (P), Θˢ (P), Λᵛ (P), Λʷ (P)] with pair i = k_index·|R| + r_index.
use nalgebra::Vector3;

use super::objective::PairFeatures;
use super::target::{check_state, MIN_TARGET_LENGTH};
use super::{ExposureError, ExposureObjective};

/// Shear rows are masked where |v̂ × ŵ| is below this (the wedge is within about 0.57° of 0° or
/// 180°, where the direction of v⃗ × w⃗ is lost in the noise).
pub const SHEAR_MIN_SINE: f64 = 1e-2;

/// A pair is invalid at a state where |v⃗| < this · |v⃗₀| (or the same for w): the feature point
/// has collapsed onto the target line.
pub const COLLAPSE_RATIO: f64 = 1e-6;

/// The reason of a pair whose feature values overflow or underflow at a state.
const DEGENERATE: &str = "degenerate geometry: the feature values are not finite at this state";

/// O(x) with its validity (DESIGN.md §4).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// The 4P values [Θᵉ, Θˢ, Λᵛ, Λʷ] (dimensionless); 0 where not valid, never NaN.
    pub values: Vec<f64>,
    /// Which values are valid (4P): a pair's four rows, minus the shear row where
    /// |v̂ × ŵ| < [`SHEAR_MIN_SINE`].
    pub valid: Vec<bool>,
    /// v (m) per pair; NaN where the ring missed at the request.
    pub v: Vec<Vector3<f64>>,
    /// w (m) per pair; NaN where the ring missed at the request.
    pub w: Vec<Vector3<f64>>,
    /// ∠(v⃗, w⃗) (rad) per pair; NaN exactly where the pair is invalid.
    pub wedge_angle: Vec<f64>,
    /// Per pair: `None` when all four rows are valid, else why not (ring miss, collapse, or
    /// the shear mask).
    pub reasons: Vec<Option<String>>,
}

/// The geometry of one pair at a state: e = q₂ − q₁, v⃗ = v − D(k), w⃗ = w − D(k), v, w (m).
#[derive(Debug, Clone, Copy)]
pub(super) struct PairGeometry {
    pub e: Vector3<f64>,
    pub a: Vector3<f64>,
    pub b: Vector3<f64>,
    pub v: Vector3<f64>,
    pub w: Vector3<f64>,
}

/// One pair evaluated at a state.
#[derive(Debug, Clone)]
pub(super) enum PairState<'a> {
    /// No feature points (the ring missed at the request).
    Missed(String),
    /// Feature points, but the geometry is degenerate at this state.
    Collapsed {
        geometry: PairGeometry,
        reason: String,
    },
    /// Valid, with finite values; `shear_masked` carries the reason when the shear row is
    /// masked (and `values.shear` is None).
    Valid {
        features: &'a PairFeatures,
        geometry: PairGeometry,
        values: PairValues,
        shear_masked: Option<String>,
    },
}

/// The observed values of one valid pair (paper Eq. 4–9).
#[derive(Debug, Clone, Copy)]
pub(super) struct PairValues {
    /// Θᵉ = cos∠(v⃗, w⃗).
    pub cosine: f64,
    /// Λᵛ, Λʷ = |v⃗|/|v⃗₀|, |w⃗|/|w⃗₀|.
    pub stretch: [f64; 2],
    /// Θˢ = cos∠(v⃗ × w⃗, d), None where masked.
    pub shear: Option<f64>,
}

impl ExposureObjective {
    /// O(x) and its validity at state `x` (m).
    ///
    /// # Errors
    /// [`ExposureError::InvalidState`] when `x` does not fit the mesh.
    pub fn observe(&self, x: &[Vector3<f64>]) -> Result<Observation, ExposureError> {
        check_state(self.dissection.mesh(), x)?;
        let n = self.n_pairs();
        let nan = Vector3::repeat(f64::NAN);
        let mut obs = Observation {
            values: vec![0.0; 4 * n],
            valid: vec![false; 4 * n],
            v: vec![nan; n],
            w: vec![nan; n],
            wedge_angle: vec![f64::NAN; n],
            reasons: vec![None; n],
        };
        for i in 0..n {
            match self.pair_state(i, x) {
                PairState::Missed(reason) => obs.reasons[i] = Some(reason),
                PairState::Collapsed { geometry, reason } => {
                    obs.v[i] = geometry.v;
                    obs.w[i] = geometry.w;
                    obs.reasons[i] = Some(reason);
                }
                PairState::Valid {
                    geometry: g,
                    values,
                    shear_masked,
                    ..
                } => {
                    obs.v[i] = g.v;
                    obs.w[i] = g.w;
                    obs.values[i] = values.cosine;
                    obs.wedge_angle[i] = values.cosine.acos();
                    obs.values[2 * n + i] = values.stretch[0];
                    obs.values[3 * n + i] = values.stretch[1];
                    for group in [0, 2, 3] {
                        obs.valid[group * n + i] = true;
                    }
                    if let Some(value) = values.shear {
                        obs.values[n + i] = value;
                        obs.valid[n + i] = true;
                    } else {
                        obs.reasons[i] = shear_masked;
                    }
                }
            }
        }
        Ok(obs)
    }

    /// 𝓔 = o* − O(x) at state `x` (paper Eq. 2), 0 where a value is not valid.
    ///
    /// # Errors
    /// [`ExposureError::InvalidState`] when `x` does not fit the mesh.
    pub fn error(&self, x: &[Vector3<f64>]) -> Result<Vec<f64>, ExposureError> {
        let obs = self.observe(x)?;
        Ok(self.error_of(&obs))
    }

    /// 𝓔 = o* − O for an observation made with this objective, 0 where not valid.
    pub fn error_of(&self, observation: &Observation) -> Vec<f64> {
        observation
            .values
            .iter()
            .zip(&observation.valid)
            .zip(&self.target)
            .map(|((o, &valid), t)| if valid { t - o } else { 0.0 })
            .collect()
    }

    /// Pair `i` at a state already checked.
    pub(super) fn pair_state(&self, i: usize, x: &[Vector3<f64>]) -> PairState<'_> {
        let pair = &self.pairs[i];
        let features = match &pair.features {
            Ok(f) => f,
            Err(miss) => return PairState::Missed(miss.to_string()),
        };
        let [q1, q2] = self.dissection.points_unchecked(x);
        let e = q2 - q1;
        let c = q1 + e * pair.k;
        let (v, w) = (features.v.position(x), features.w.position(x));
        let geometry = PairGeometry {
            e,
            a: v - c,
            b: w - c,
            v,
            w,
        };
        if e.norm() < MIN_TARGET_LENGTH {
            return PairState::Collapsed {
                geometry,
                reason: format!(
                    "the target collapsed: |q2 - q1| = {:.3e} m (minimum {:.0e} m)",
                    e.norm(),
                    MIN_TARGET_LENGTH
                ),
            };
        }
        for (name, vector, initial) in [
            ("v", geometry.a, features.initial_lengths[0]),
            ("w", geometry.b, features.initial_lengths[1]),
        ] {
            if vector.norm() < COLLAPSE_RATIO * initial {
                return PairState::Collapsed {
                    geometry,
                    reason: format!(
                        "feature point {name} collapsed onto D(k): |{name} - c| = {:.3e} m",
                        vector.norm()
                    ),
                };
            }
        }
        let sine = geometry.a.normalize().cross(&geometry.b.normalize()).norm();
        let shear_masked = (sine < SHEAR_MIN_SINE).then(|| {
            format!(
                "shear masked: |v^ x w^| = {sine:.2e} < {SHEAR_MIN_SINE:.0e} (wedge within \
                 {:.2} deg of 0 or 180)",
                SHEAR_MIN_SINE.asin().to_degrees()
            )
        });
        let (la, lb) = (geometry.a.norm(), geometry.b.norm());
        let values = PairValues {
            cosine: (geometry.a.dot(&geometry.b) / (la * lb)).clamp(-1.0, 1.0),
            stretch: [
                la / features.initial_lengths[0],
                lb / features.initial_lengths[1],
            ],
            shear: shear_masked.is_none().then(|| {
                let u = geometry.a.cross(&geometry.b);
                let d = geometry.e / geometry.e.norm();
                (u.dot(&d) / u.norm()).clamp(-1.0, 1.0)
            }),
        };
        let [cosine, stretch_v, stretch_w] = [values.cosine, values.stretch[0], values.stretch[1]];
        if ![cosine, stretch_v, stretch_w, values.shear.unwrap_or(0.0)]
            .iter()
            .all(|v| v.is_finite())
        {
            // Over- or underflowing feature vectors (a state far outside the tissue's scale):
            // the pair cannot be observed, and J_O has no rows for it.
            return PairState::Collapsed {
                geometry,
                reason: DEGENERATE.into(),
            };
        }
        PairState::Valid {
            features,
            geometry,
            values,
            shear_masked,
        }
    }
}
