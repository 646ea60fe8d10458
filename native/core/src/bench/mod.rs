//! Benchmarks measured side by side in one run (`sdfm bench`); results are ratios against a
//! baseline measured in the same process, never absolute claims.

pub mod bandwidth;
pub mod checksum;
pub mod timing;
pub mod model_decode;
pub mod obj_parse;
pub mod texture;
