//! The core's reports as typed Python objects: frozen classes whose attributes are the report's
//! fields, with the core's names and types (`_native.pyi` lists them; `tests/test_stubs.py`
//! checks both), instead of JSON strings read back as `dict[str, Any]`. Each conversion
//! destructures the core's struct exhaustively, so a field added there fails to compile here
//! until the class has it. `to_dict()` gives the plain dict (the report's JSON) where a caller
//! writes it out.

use pyo3::prelude::*;
use std::path::PathBuf;

/// A core value as a Python attribute holds it.
pub trait Field<T> {
    fn field(self) -> T;
}

macro_rules! unchanged {
    ($($t:ty),*) => { $(impl Field<$t> for $t { fn field(self) -> $t { self } })* };
}
unchanged!(f64, f32, u64, u32, usize, i64, i32, bool, String);

impl Field<String> for PathBuf {
    fn field(self) -> String {
        self.display().to_string()
    }
}

impl Field<String> for sdfm::dataset::Unit {
    /// The unit as files write it (`mm`, `cm`, `m`, `unknown`).
    fn field(self) -> String {
        serde_json::to_value(self).expect("units serialise").as_str().unwrap_or("unknown").to_string()
    }
}

impl Field<String> for sdfm::model::Protocol {
    /// The protocol's name as model files write it (`rig`, `studio`, `mixed`).
    fn field(self) -> String {
        self.name().to_string()
    }
}

impl<T: Field<U>, U> Field<Vec<U>> for Vec<T> {
    fn field(self) -> Vec<U> {
        self.into_iter().map(Field::field).collect()
    }
}

impl<T: Field<U>, U> Field<Option<U>> for Option<T> {
    fn field(self) -> Option<U> {
        self.map(Field::field)
    }
}

/// `report!(PyName = core::Type { field: PythonSideType, … })`: the class, its conversion from
/// the core's value, `to_dict()` and a `repr` showing the JSON.
macro_rules! report {
    ($(#[doc = $doc:literal])* $name:ident = $core:path { $($field:ident: $ty:ty),* $(,)? }) => {
        $(#[doc = $doc])*
        #[pyclass(module = "sdfm._native", frozen)]
        #[derive(Clone)]
        pub struct $name {
            $(#[pyo3(get)] pub $field: $ty,)*
            /// The core's report as JSON, for `to_dict()`.
            json: String,
        }

        impl Field<$name> for $core {
            fn field(self) -> $name {
                let json = serde_json::to_string(&self).expect("reports serialise");
                let $core { $($field),* } = self;
                $name { $($field: Field::field($field),)* json }
            }
        }

        #[pymethods]
        impl $name {
            /// The report as plain Python values (its JSON, parsed).
            fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
                py.import("json")?.call_method1("loads", (&self.json,))
            }

            fn __repr__(&self) -> String {
                format!("{}({})", stringify!($name), self.json)
            }
        }
    };
}

report!(
    /// Something `sdfm doctor` found missing, with the command that fixes it.
    Problem = sdfm::doctor::Problem { what: String, fix: String }
);

report!(
    /// What libtorch, CUDA and device this process has (`sdfm doctor`).
    RuntimeInfo = sdfm::doctor::RuntimeInfo {
        sdfm_version: String,
        torch_version: String,
        torch_version_loaded: Option<String>,
        libtorch_loaded: Option<String>,
        cuda_library: Option<String>,
        cuda_reason: String,
        cuda_available: bool,
        cuda_devices: i64,
        auto_device: String,
        threads: i32,
        problems: Vec<Problem>,
    }
);

report!(
    /// Mean losses of one training epoch; `validation_error` in the report's unit.
    EpochStats = sdfm::train::checkpoint::EpochStats {
        epoch: usize,
        loss: f64,
        geometry_l1: f64,
        albedo_l1: f64,
        kl_id: f64,
        kl_exp: f64,
        validation_error: Option<f64>,
    }
);

report!(
    /// What a training run did (`sdfm.model.train`).
    TrainReport = sdfm::train::TrainReport {
        history: Vec<EpochStats>,
        final_loss: f64,
        validation_error: Option<f64>,
        unit: String,
        validation_subjects: Vec<u32>,
        seconds: f64,
        steps: u64,
        device: String,
        protocol: String,
    }
);

report!(
    /// A model against the PCA + mean-delta linear baseline on held-out subjects.
    LinearComparison = sdfm::eval::quality_bar::LinearComparison {
        model_error: f64,
        linear_error: f64,
        unit: String,
        frames: usize,
        held_out_subjects: Vec<u32>,
        train_subjects: usize,
        identity_components: usize,
    }
);

report!(
    /// Subject indices of each split.
    Splits = sdfm::dataset::Splits { train: Vec<u32>, validation: Vec<u32>, test: Vec<u32> }
);

report!(
    /// The rigid-stabilisation residual of one shape.
    ShapeResidual = sdfm::dataset::build::ShapeResidual { subject: String, shape: String, rms: f32 }
);

report!(
    /// What a dataset build (folder import or ICT-FaceKit) wrote.
    BuildReport = sdfm::dataset::build::BuildReport {
        samples: usize,
        subjects: usize,
        expressions: usize,
        frames: usize,
        splits: Splits,
        stabilization: Vec<ShapeResidual>,
        frame_stabilization_max: f32,
        fit_residual_mean: f32,
        fit_residual_max: f32,
    }
);

report!(
    /// Counts, names, splits, unit and size of a dataset file (`sdfm dataset info`).
    DatasetInfo = sdfm::dataset::summary::DatasetInfo {
        path: String,
        size_bytes: u64,
        version: u32,
        unit: String,
        vertices: usize,
        triangles: usize,
        uvs: usize,
        samples: usize,
        static_shapes: usize,
        dynamic_frames: usize,
        subjects: Vec<String>,
        expressions: Vec<String>,
        sequences: Vec<String>,
        splits: Splits,
        has_albedo: bool,
        landmarks: usize,
        landmark_layout: Option<String>,
        textures: usize,
        texture_size: Option<usize>,
        seed: Option<u64>,
        importer: Option<String>,
        head: Option<String>,
        max_linear_fit_residual: f32,
        mean_linear_fit_residual: f32,
        checksum: String,
    }
);

report!(
    /// What a dataset export wrote.
    ExportReport = sdfm::dataset::export::ExportReport { subjects: usize, meshes: usize, textures: usize }
);

report!(
    /// What the built-in database's generator wrote; `path` is the dataset file.
    SynthSummary = sdfm::synth::SynthSummary {
        path: String,
        subjects: usize,
        expressions: usize,
        static_samples: usize,
        dynamic_frames: usize,
        sequences: usize,
        vertices: usize,
        triangles: usize,
        textures: usize,
        texture_size: usize,
        seconds: f64,
        bytes: u64,
    }
);

report!(
    /// Files written, warnings and summary lines of an application job (`sdfm.apps.train_landmarks`).
    JobReport = sdfm::apps::jobs::JobReport { files: Vec<String>, warnings: Vec<String>, summary: Vec<String> }
);

report!(
    /// Losses of one albedo training step (the last critic step's D terms; 0 where a term is off).
    StepLosses = sdfm::train::albedo::StepLosses { step: usize, critic: f64, gradient_penalty: f64, adversarial: f64, l1: f64, vgg: f64 }
);

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    macro_rules! add_classes {
        ($($class:ty),*) => { $(m.add_class::<$class>()?;)* };
    }
    add_classes!(Problem, RuntimeInfo, EpochStats, TrainReport, LinearComparison, Splits, ShapeResidual, BuildReport, DatasetInfo, ExportReport, SynthSummary, JobReport, StepLosses);
    Ok(())
}
