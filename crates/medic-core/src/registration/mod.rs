//! Registration of the model to an observed point cloud (tissueState, paper §IV-C Eq. 17,
//! DESIGN.md §4): Chamfer terms in both directions between fixed barycentric samples on the
//! visible faces and the cloud, added to the energy as soft attachments with correspondences
//! recomputed each outer (ICP) iteration.
mod correspondence;
mod error;
mod observation;
mod surfels;

pub use correspondence::{
    chamfer_attachments, ChamferCounts, CloudIndex, SurfacePoint, FACE_SAMPLES,
};
pub use error::RegistrationError;
pub use observation::{PointCloudObservation, RegistrationReport};
