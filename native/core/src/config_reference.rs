//! docs/config.md, rendered from every configuration type's keys (`sdfm config reference`), and
//! the test that fails when the file and the types disagree.

use crate::apps::fit::FitConfig;
use crate::apps::landmarks::{LandmarkConfig, LandmarkNetConfig, LandmarkTrainConfig};
use crate::dataset::build::BuildOptions;
use crate::dataset::stabilize::StabilizeOptions;
use crate::model::{patch_discriminator, super_resolution, Config};
use crate::settings::{self, section, Settings};
use crate::synth::SynthConfig;
use crate::train::albedo::TrainConfig;

/// One section of the reference: the type it renders, the TOML table it sits in (for a nested
/// configuration), and whether a TOML block reads back as the defaults of the file type it
/// belongs to (`Root`, which holds the nested tables).
#[cfg_attr(not(test), allow(dead_code))] // the checks are for the tests
struct Entry {
    table: Option<&'static str>,
    render: fn(Option<&str>) -> String,
    check_keys: fn() -> Result<(), String>,
    reads_back_as_default: fn(&str) -> Result<bool, String>,
}

fn entry<T: Settings, Root: Settings + PartialEq>(table: Option<&'static str>) -> Entry {
    Entry {
        table,
        render: section::<T>,
        check_keys: settings::check_keys::<T>,
        reads_back_as_default: |block| toml::from_str::<Root>(block).map(|r| r == Root::default()).map_err(|e| e.to_string()),
    }
}

fn entries() -> Vec<Entry> {
    vec![
        entry::<Config, Config>(None),
        entry::<TrainConfig, TrainConfig>(None),
        entry::<super_resolution::Config, TrainConfig>(Some("generator")),
        entry::<patch_discriminator::Config, TrainConfig>(Some("discriminator")),
        entry::<FitConfig, FitConfig>(None),
        entry::<LandmarkConfig, LandmarkConfig>(None),
        entry::<LandmarkNetConfig, LandmarkConfig>(Some("network")),
        entry::<LandmarkTrainConfig, LandmarkConfig>(Some("training")),
        entry::<SynthConfig, SynthConfig>(None),
        entry::<BuildOptions, BuildOptions>(None),
        entry::<StabilizeOptions, BuildOptions>(Some("stabilize")),
    ]
}

/// The text of docs/config.md.
pub fn markdown() -> String {
    settings::markdown(&entries().iter().map(|e| (e.render)(e.table)).collect::<Vec<_>>())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settings::Settings;

    fn docs_file() -> std::path::PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/config.md")
    }

    #[test]
    fn every_type_documents_each_of_its_keys_once() {
        for e in entries() {
            (e.check_keys)().unwrap();
        }
    }

    #[test]
    fn docs_config_md_is_the_rendered_reference() {
        let on_disk = std::fs::read_to_string(docs_file()).unwrap_or_default();
        assert!(
            on_disk == markdown(),
            "docs/config.md differs from the configuration types' keys: run `sdfm config reference > docs/config.md` (or fix the KEYS table)"
        );
    }

    /// File → type → docs → file: each section's TOML block in the docs reads back as the
    /// defaults, and a file of non-default values reads back as itself.
    #[test]
    fn the_documented_defaults_read_back_and_files_round_trip() {
        let docs = std::fs::read_to_string(docs_file()).unwrap();
        let sections: Vec<&str> = docs.split("\n## ").skip(1).collect();
        let entries = entries();
        assert_eq!(sections.len(), entries.len());
        for (text, e) in sections.iter().zip(&entries) {
            if let Some(block) = text.split("```toml\n").nth(1).and_then(|b| b.split("```").next()) {
                assert_eq!((e.reads_back_as_default)(block), Ok(true), "section `{}`", text.lines().next().unwrap_or(""));
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let changed = Config::default().with_overrides(&serde_json::json!({"n_id": 8, "decoder_widths": [64, 32], "learning_rate_schedule": "constant", "device": "cpu"})).unwrap();
        reads_back(&changed, &dir.path().join("model.toml"));
        let landmarks = LandmarkConfig::default().with_overrides(&serde_json::json!({"network": {"center": "nose_tip"}, "training": {"epochs": 3}})).unwrap();
        assert_eq!((landmarks.network.center, landmarks.network.hidden, landmarks.training.epochs), (crate::apps::landmarks::Center::NoseTip, 256, 3));
        reads_back(&landmarks, &dir.path().join("landmarks.json"));
        let albedo = TrainConfig::default().with_overrides(&serde_json::json!({"steps": 5, "generator": {"linear_kernel": 3}})).unwrap();
        reads_back(&albedo, &dir.path().join("albedo.toml"));
        refused_naming_file_and_key::<TrainConfig>(&dir.path().join("albedo.toml"), "[generator]\nlinear_kernal = 3\n", "linear_kernal");
        let synth = SynthConfig::default().with_overrides(&serde_json::json!({"subjects": 70, "detail_rms": 0.1, "unit": "cm"})).unwrap();
        reads_back(&synth, &dir.path().join("synth.toml"));
        assert!(SynthConfig::default().with_overrides(&serde_json::json!({"dynamic_subjects": 60})).unwrap_err().to_string().contains("dynamic_subjects"));
        // Unset options are left out of the file and read back unset; a nested table keeps its other keys.
        let build = BuildOptions::default().with_overrides(&serde_json::json!({"validation": 2, "stabilize": {"mode": "similarity", "stable_vertices": [0, 5, 9]}})).unwrap();
        assert_eq!((build.validation, build.test, build.stabilize.trim), (Some(2), None, StabilizeOptions::default().trim));
        reads_back(&build, &dir.path().join("build.toml"));
        refused_naming_file_and_key::<BuildOptions>(&dir.path().join("build.toml"), "[stabilize]\nmoed = \"off\"\n", "moed");
    }

    /// `value` written to `path` (JSON by extension, else TOML) reads back as itself.
    fn reads_back<T: Settings + PartialEq + std::fmt::Debug>(value: &T, path: &std::path::Path) {
        let text = if path.extension().is_some_and(|e| e == "json") { serde_json::to_string(value).unwrap() } else { toml::to_string(value).unwrap() };
        std::fs::write(path, text).unwrap();
        assert_eq!(&T::from_file(path).unwrap(), value);
    }

    /// A file `text` with the unknown key `key` is refused, naming the file and the key.
    fn refused_naming_file_and_key<T: Settings + std::fmt::Debug>(path: &std::path::Path, text: &str, key: &str) {
        std::fs::write(path, text).unwrap();
        let err = T::from_file(path).unwrap_err().to_string();
        assert!(err.contains(&path.file_name().unwrap().to_string_lossy().to_string()) && err.contains(key), "{err}");
    }
}
