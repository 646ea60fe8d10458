//! The linear models the paper compares against: PCA identity with delta blendshapes, the
//! multilinear (Tucker/HOSVD) identity × expression tensor model, and a closed-form bilinear
//! model (deltas linear in the identity code). Computed with libtorch on the CPU in f64.

pub mod bilinear;
pub mod linear_rig;
pub mod pca;
pub mod tucker;

pub use bilinear::Bilinear;
pub use linear_rig::{LinearRig, PcaBlendshapes};
pub use pca::Pca;
pub use tucker::Tucker;
