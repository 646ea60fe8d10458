//! Applications of a trained face model (§4.3): blendweight animations, editing, fitting,
//! retargeting and 2D-landmark capture. They see the model through [`FaceRig`], the three
//! operations the paper's applications need (E_id, E_exp, D), so each is written once.

pub mod arkit;
pub mod cache;
pub mod capture;
pub mod edit;
pub mod evaluate;
pub mod fit;
pub mod jobs;
pub mod landmarks;
pub mod model_rig;
pub mod performance;
pub mod retarget;
pub mod rig;
#[cfg(test)]
pub(crate) mod testing;

pub use performance::Performance;
pub use model_rig::ModelRig;
pub use rig::FaceRig;
