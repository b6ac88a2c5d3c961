//! Constraint families of the elastic energy, one per file (DESIGN.md §3). Each stores its rest
//! data and stiffness k (N/m, compliance α = 1/k) and gives its value C, energy ½kC² and the
//! analytic gradient.
mod attachment;
mod distance;
mod shape_matching;
mod volume;

pub use attachment::{Attachment, Attachments, Disc};
pub use distance::DistanceConstraints;
pub use shape_matching::ShapeMatchingConstraints;
pub use volume::VolumeConstraints;
