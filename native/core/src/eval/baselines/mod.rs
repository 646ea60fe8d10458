//! The linear models the paper compares against: PCA identity with delta blendshapes, and the
//! multilinear (Tucker/HOSVD) identity × expression tensor model. Computed with libtorch on the
//! CPU in f64.

pub mod linear_rig;
pub mod pca;
pub mod tucker;

pub use linear_rig::{LinearRig, PcaBlendshapes};
pub use pca::Pca;
pub use tucker::Tucker;
