//! The cloud's surface as surfels: a flat disc per cloud point, fitted to its nearest
//! neighbours, so the registration pulls onto the observed surface rather than onto its
//! discrete points, which pin the fit along the surface (on a 5 mm push seen through every 4th
//! pixel, point pairs left the vertex error 1.84× below the undeformed model's, surfels 6.2×).
//! Fitting takes about 1 ms per 1000 points on two cores.
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use std::num::NonZero;

use crate::dynamics::constraints::Disc;
use crate::dynamics::symmetric_eigen;

/// Neighbours (the point included) whose covariance gives a disc's normal.
const NEIGHBOURS: usize = 10;
/// A disc's radius is the distance to this neighbour (the point itself is 0): on a regular
/// grid of spacing h, about h, so neighbouring discs overlap and leave no gaps.
const RADIUS_NEIGHBOUR: usize = 4;
/// Radii are capped at this multiple of the median, so sparse outliers do not widen every
/// query's candidate ball.
const RADIUS_CAP: f64 = 3.0;
/// The fewest fits per rayon task.
const FITS_PER_TASK: usize = 256;
/// Neighbourhoods thinner than this across their second direction (ratio of the middle to the
/// largest covariance eigenvalue: the neighbours lie on a line) have no normal: the point
/// stays a point.
const MIN_SPREAD: f64 = 1e-6;

/// One disc per cloud point (`None` where its neighbours do not span a plane).
pub struct Surfels {
    discs: Vec<Option<Disc>>,
    max_radius: f64,
}

impl Surfels {
    /// Fits a disc to each of `points` (indexed by `tree`).
    pub fn fit(tree: &ImmutableKdTree<f64, 3>, points: &[Vector3<f64>]) -> Self {
        let Some(count) = NonZero::new(NEIGHBOURS.min(points.len())) else {
            return Self {
                discs: Vec::new(),
                max_radius: 0.0,
            };
        };
        let fitted: Vec<Option<Disc>> = points
            .par_iter()
            .with_min_len(FITS_PER_TASK)
            .map(|p| {
                let near = tree.nearest_n::<SquaredEuclidean>(&[p.x, p.y, p.z], count);
                let radius = near.get(RADIUS_NEIGHBOUR)?.distance.sqrt();
                let members = || near.iter().map(|n| points[n.item as usize]);
                let mean = members().sum::<Vector3<f64>>() / near.len() as f64;
                let covariance: Matrix3<f64> =
                    members().map(|q| (q - mean) * (q - mean).transpose()).sum();
                let (values, vectors) = symmetric_eigen(&covariance);
                let mut order = [0, 1, 2];
                order.sort_unstable_by(|&a, &b| values[a].total_cmp(&values[b]));
                let normal = vectors.column(order[0]).into_owned();
                let planar = values[order[1]] > MIN_SPREAD * values[order[2]];
                // Coordinates so large that squares overflow give no disc either.
                (planar && radius.is_finite() && normal.iter().all(|c| c.is_finite()))
                    .then_some(Disc { normal, radius })
            })
            .collect();
        let mut radii: Vec<f64> = fitted.iter().flatten().map(|d| d.radius).collect();
        let cap = if radii.is_empty() {
            0.0
        } else {
            let middle = radii.len() / 2;
            RADIUS_CAP * *radii.select_nth_unstable_by(middle, f64::total_cmp).1
        };
        let discs: Vec<Option<Disc>> = fitted
            .into_iter()
            .map(|disc| {
                disc.map(|d| Disc {
                    radius: d.radius.min(cap),
                    ..d
                })
            })
            .collect();
        let max_radius = discs.iter().flatten().map(|d| d.radius).fold(0.0, f64::max);
        Self { discs, max_radius }
    }

    /// The cloud point whose disc (the point itself where it has none) comes nearest `query`,
    /// the lowest index among equals. `nearest` is the cloud point nearest `query` and
    /// `distance` (m) its distance: every disc point closer than that lies on a disc centred
    /// within `distance` + the largest radius, so only those are searched.
    pub fn nearest(
        &self,
        tree: &ImmutableKdTree<f64, 3>,
        points: &[Vector3<f64>],
        query: &Vector3<f64>,
        (nearest, distance): (usize, f64),
    ) -> usize {
        let reach = distance + self.max_radius;
        let candidates =
            tree.within_unsorted::<SquaredEuclidean>(&[query.x, query.y, query.z], reach * reach);
        let mut best = (distance, nearest);
        for candidate in candidates {
            let j = candidate.item as usize;
            let Some(disc) = &self.discs[j] else { continue };
            let d = disc.offset(&points[j], query).norm();
            if (d, j) < best {
                best = (d, j);
            }
        }
        best.1
    }

    /// The disc of cloud point `j`, if it has one.
    pub fn disc(&self, j: usize) -> Option<Disc> {
        self.discs[j]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fitted(points: &[Vector3<f64>]) -> (ImmutableKdTree<f64, 3>, Surfels) {
        let coordinates: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = ImmutableKdTree::new_from_slice(&coordinates);
        let surfels = Surfels::fit(&tree, points);
        (tree, surfels)
    }

    /// A 30 × 30 grid of spacing 0.5 mm on the surface z = `height(x, y)`.
    fn sheet(height: impl Fn(f64, f64) -> f64) -> Vec<Vector3<f64>> {
        (0..900)
            .map(|k| {
                let (x, y) = (0.5e-3 * (k % 30) as f64, 0.5e-3 * (k / 30) as f64);
                Vector3::new(x, y, height(x, y))
            })
            .collect()
    }

    #[test]
    fn a_plane_grid_gets_the_planes_normal_and_about_its_spacing_as_radius() {
        let normal = Vector3::new(0.3, -0.2, 1.0).normalize();
        let points = sheet(|x, y| -(normal.x * x + normal.y * y) / normal.z);
        let (_, surfels) = fitted(&points);
        for (k, disc) in surfels.discs.iter().enumerate() {
            let disc = disc.expect("a disc on every point of a plane");
            assert!(disc.normal.dot(&normal).abs() >= 1.0 - 1e-12);
            // Inside the grid the 4th neighbour is one step away: 0.5 mm stretched by the
            // tilt (at most 0.52 mm); at its edges, farther.
            let (i, j) = (k % 30, k / 30);
            if (1..29).contains(&i) && (1..29).contains(&j) {
                assert!((0.5e-3..=0.53e-3).contains(&disc.radius), "{}", disc.radius);
            }
        }
    }

    #[test]
    fn the_nearest_disc_point_is_the_nearest_over_all_discs() {
        // A wavy sheet, queries up to 2 mm off it: against a search of every disc.
        let points = sheet(|x, y| 1e-3 * (300.0 * x).sin() * (200.0 * y).cos());
        let (tree, surfels) = fitted(&points);
        for k in 0..400 {
            let t = k as f64;
            let query = Vector3::new(
                0.015 * (0.37 * t).sin().abs(),
                0.015 * (0.53 * t).cos().abs(),
                2e-3 * (0.71 * t).sin(),
            );
            let hit = tree.nearest_one::<SquaredEuclidean>(&[query.x, query.y, query.z]);
            let j = surfels.nearest(
                &tree,
                &points,
                &query,
                (hit.item as usize, hit.distance.sqrt()),
            );
            let distance = |i: usize| {
                surfels.discs[i].map_or((query - points[i]).norm(), |d| {
                    d.offset(&points[i], &query).norm()
                })
            };
            let best = (0..points.len())
                .map(distance)
                .fold(f64::INFINITY, f64::min);
            assert!(distance(j) <= best + 1e-15 && distance(j) < hit.distance.sqrt());
        }
    }

    #[test]
    fn points_on_a_line_get_no_disc() {
        let points: Vec<Vector3<f64>> = (0..20)
            .map(|k| Vector3::new(1e-3 * k as f64, 2e-3 * k as f64, 0.0))
            .collect();
        let (_, surfels) = fitted(&points);
        assert!(surfels.discs.iter().all(Option::is_none));
    }
}
