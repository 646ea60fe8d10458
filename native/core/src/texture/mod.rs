//! Appearance (§3.4): per-vertex albedo → low-resolution UV texture → super-resolved texture;
//! the albedo/texture pairs training and the quality bar read (`pairs`).

pub mod dilate;
pub mod pairs;
pub mod pipeline;
pub mod quality;
pub mod sr_file;
pub mod uv_raster;

pub use dilate::dilate;
pub use pipeline::{bilinear_upsample, low_res_albedo};
pub use sr_file::SuperResolver;
pub use uv_raster::{rasterize, UvLayout, UvRaster};
