//! The semantic deep face model (paper §3.3): identity VAE, expression VAE, joint decoder, the
//! bundle with its metadata (`face_model`) and its file (`file`).

pub mod config;
pub mod decoder;
pub mod expression_vae;
pub mod face_model;
pub mod file;
pub mod gaussian;
pub mod identity_prior;
pub mod identity_vae;
pub mod pack;
pub mod residual;
pub mod weight_fit;

pub use config::{Architecture, Config, LearningRateSchedule, Protocol, ReestimateFrom, Training};
pub use face_model::{Expression, FaceDecoder, FaceModel, IdentityCache, ModelMeta, Normalisation};

pub mod patch_discriminator;
pub mod super_resolution;
pub mod vgg19;
#[cfg(test)]
pub(crate) mod fuzz_tests;
