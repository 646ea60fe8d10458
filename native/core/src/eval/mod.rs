//! Evaluation: linear baselines built from the same training subjects, error metrics, mesh
//! quality measures, software renders and plots, and the `sdfm eval` report.

pub mod baselines;
pub mod compare;
pub mod metrics;
pub mod plot;
pub mod render;
pub mod shapes;
#[cfg(test)]
pub(crate) mod testdata;
