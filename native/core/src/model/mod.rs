//! Networks: one file per model part.

pub mod patch_discriminator;
pub mod super_resolution;
pub mod vgg19;
