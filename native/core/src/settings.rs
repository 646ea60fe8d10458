//! One way to configure: every configuration the core has (the model's architecture and
//! training, albedo training, fitting, the landmark network) is a [`Settings`] type, read from a
//! file (TOML, or JSON where the extension says so), with overrides laid on top (CLI flags,
//! Python dicts) and checked by one `validate` — once, after the overrides; a [`Validated`] value
//! carries that check to what takes it, so it is not made again. Each type lists its
//! keys with their meaning and the measured reason for their default ([`Settings::KEYS`]);
//! `docs/config.md` is rendered from those lists ([`markdown`]) and a test fails when it differs.

use crate::{Error, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::{Map, Value};
use std::ops::Deref;
use std::path::Path;

/// A configuration that passed its [`Settings::validate`], once: made by
/// [`Settings::load_validated`] / [`Settings::with_overrides_validated`] where a configuration
/// enters from a file, flags or a dict, or by [`Validated::new`] for one built in code. What
/// takes one (training's `TrainOptions`) checks nothing again; it reads the settings through
/// `Deref`, and a change goes through [`Validated::new`] again.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(transparent)]
pub struct Validated<T>(T);

impl<T: Settings> Validated<T> {
    /// `settings`, validated.
    pub fn new(settings: T) -> Result<Self> {
        settings.validate()?;
        Ok(Validated(settings))
    }

    /// A copy with `change` made, validated again.
    pub fn changed(&self, change: impl FnOnce(&mut T)) -> Result<Self>
    where
        T: Clone,
    {
        let mut settings = self.0.clone();
        change(&mut settings);
        Self::new(settings)
    }
}

impl<T> Validated<T> {
    pub fn into_inner(self) -> T {
        self.0
    }
}

impl<T> Deref for Validated<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

/// The defaults, which validate ([`check_keys`] checks it for every type).
impl<T: Settings> Default for Validated<T> {
    fn default() -> Self {
        Validated(T::default())
    }
}

/// One key of a configuration: what it means and why its default is what it is (`why` starts
/// with "Why"; `""` where the default carries no reason beyond its meaning, e.g. the paper's
/// value or a count to taste).
#[derive(Clone, Copy, Debug)]
pub struct Key {
    pub name: &'static str,
    pub meaning: &'static str,
    pub why: &'static str,
}

/// A configuration: serialisable keys with defaults, documented in [`Settings::KEYS`].
pub trait Settings: Serialize + DeserializeOwned + Default {
    /// The heading of its section in docs/config.md.
    const TITLE: &'static str;
    /// Where it is used (which command's `--config`, which file keeps it).
    const USED_BY: &'static str;
    /// Every key it serialises, once, in the order the docs show them.
    const KEYS: &'static [Key];

    /// Checks values the types alone allow but the code cannot use.
    fn validate(&self) -> Result<()>;

    /// Reads `path` (JSON if its extension is `.json`, else TOML; missing keys take their
    /// defaults, unknown keys are errors naming the file), lays `overrides` on top and validates
    /// once.
    fn load(path: Option<&Path>, overrides: &Value) -> Result<Self> {
        Self::load_validated(path, overrides).map(Validated::into_inner)
    }

    /// [`Settings::load`], keeping the proof of its check for what takes a [`Validated`].
    fn load_validated(path: Option<&Path>, overrides: &Value) -> Result<Validated<Self>> {
        let base = match path {
            Some(path) => Self::parse_file(path)?,
            None => Self::default(),
        };
        base.with_overrides_validated(overrides)
    }

    /// [`Settings::load`] without overrides.
    fn from_file(path: &Path) -> Result<Self> {
        Self::load(Some(path), &Value::Object(Map::new()))
    }

    /// The file's keys on top of the defaults, not yet validated.
    fn parse_file(path: &Path) -> Result<Self> {
        let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
        // Before the read: a FIFO would block, and a settings file is a few kB, never gigabytes.
        if !meta.is_file() || meta.len() > MAX_SETTINGS_BYTES {
            return Err(Error::format(path, None, format!("not a settings file: {}", if meta.is_file() { format!("{} bytes, more than the {MAX_SETTINGS_BYTES} a settings file may have", meta.len()) } else { "not a regular file".into() })));
        }
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        if path.extension().is_some_and(|e| e == "json") {
            serde_json::from_str(&text).map_err(|e| Error::format(path, Some(format!("line {}", e.line())), e.to_string()))
        } else {
            toml::from_str(&text).map_err(|e| Error::format(path, None, e.to_string()))
        }
    }

    /// `overrides` (a JSON object: flags, a Python dict; nested tables merge key by key) on top of
    /// `self`, validated.
    fn with_overrides(&self, overrides: &Value) -> Result<Self> {
        self.with_overrides_validated(overrides).map(Validated::into_inner)
    }

    /// [`Settings::with_overrides`], keeping the proof of its check.
    fn with_overrides_validated(&self, overrides: &Value) -> Result<Validated<Self>> {
        let Value::Object(map) = overrides else {
            return Err(Error::invalid("config", overrides, "expected a dict of settings"));
        };
        let mut merged = serde_json::to_value(self).expect("settings serialise");
        merge(&mut merged, map);
        let settings: Self = serde_json::from_value(merged).map_err(|e| self.name_the_bad_override(map, e))?;
        Validated::new(settings)
    }

    /// An error naming the override serde refused (serde's own message does not always name the
    /// key, e.g. for an unknown enum variant): the first key that fails alone.
    fn name_the_bad_override(&self, overrides: &Map<String, Value>, error: serde_json::Error) -> Error {
        let fails_alone = |key: &String, value: &Value| {
            let mut one = serde_json::to_value(self).expect("settings serialise");
            merge(&mut one, &Map::from_iter([(key.clone(), value.clone())]));
            serde_json::from_value::<Self>(one).is_err()
        };
        match overrides.iter().find(|(k, v)| fails_alone(k, v)) {
            Some((key, value)) => Error::invalid(key.as_str(), value, error.to_string()),
            None => Error::invalid("config", Value::Object(overrides.clone()), error.to_string()),
        }
    }
}

/// Lays `overrides` onto `base`; an object onto an object merges key by key.
fn merge(base: &mut Value, overrides: &Map<String, Value>) {
    for (key, value) in overrides {
        match (base.get_mut(key), value) {
            (Some(Value::Object(inner)), Value::Object(nested)) => {
                let mut inner_value = Value::Object(std::mem::take(inner));
                merge(&mut inner_value, nested);
                base[key] = inner_value;
            }
            _ => base[key] = value.clone(),
        }
    }
}

/// Overrides built from optional flags: a flag not given leaves its key alone.
#[derive(Default)]
pub struct Overrides(Map<String, Value>);

impl Overrides {
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets `key` (a dotted path for a nested table: `training.epochs`) when `value` is given.
    pub fn set(mut self, key: &str, value: Option<impl Serialize>) -> Self {
        if let Some(value) = value {
            let value = serde_json::to_value(value).expect("flag values serialise");
            let mut table = &mut self.0;
            let mut parts: Vec<&str> = key.split('.').collect();
            let last = parts.pop().expect("split yields one part");
            for part in parts {
                let entry = table.entry(part).or_insert_with(|| Value::Object(Map::new()));
                table = entry.as_object_mut().expect("a dotted key's parents are tables");
            }
            table.insert(last.to_string(), value);
        }
        self
    }

    pub fn into_value(self) -> Value {
        Value::Object(self.0)
    }
}

/// The keys `settings` serialises to (sorted: serde_json's map is ordered by key).
pub fn serialised_keys(settings: &impl Serialize) -> Vec<String> {
    match serde_json::to_value(settings).expect("settings serialise") {
        Value::Object(map) => map.into_iter().map(|(k, _)| k).collect(),
        _ => unreachable!("settings are structs"),
    }
}

/// A key's default as TOML writes it (`[512, 512, 128]`, `"auto"`, `0.0001`); `None` for a table
/// or an unset option (TOML has no null: the key is left out).
fn toml_value(value: &Value) -> Option<String> {
    if value.is_object() || value.is_null() {
        return None;
    }
    let v = toml::Value::try_from(shortest_floats(value)).expect("defaults are TOML values");
    Some(v.to_string())
}

/// `value` with each number that is exactly an f32 written as the f32's shortest decimal (an f32
/// key's 0.05 reaches JSON as 0.05000000074505806; both read back as the same f32).
fn shortest_floats(value: &Value) -> Value {
    match value {
        Value::Number(n) if n.is_f64() => {
            let x = n.as_f64().expect("an f64");
            let shortest: f64 = (x as f32).to_string().parse().expect("an f32 prints as a number");
            if (x as f32) as f64 == x && shortest.is_finite() { Value::from(shortest) } else { value.clone() }
        }
        Value::Array(items) => Value::Array(items.iter().map(shortest_floats).collect()),
        _ => value.clone(),
    }
}

/// The section of docs/config.md for `T`: a TOML block of every default (a file that reads back as
/// `T::default()`), then each key's meaning and reason. `table`: the TOML table it sits in, for a
/// nested configuration (`generator` in albedo training).
pub fn section<T: Settings>(table: Option<&str>) -> String {
    let defaults = serde_json::to_value(T::default()).expect("settings serialise");
    let mut toml_block = String::new();
    if let Some(t) = table {
        toml_block.push_str(&format!("[{t}]\n"));
    }
    let mut keys = String::new();
    for key in T::KEYS {
        let value = &defaults[key.name];
        match toml_value(value) {
            Some(v) => {
                toml_block.push_str(&format!("{} = {v}\n", key.name));
                keys.push_str(&format!("- **`{}`** = `{v}` — {}", key.name, key.meaning));
            }
            None if value.is_null() => keys.push_str(&format!("- **`{}`** (unset) — {}", key.name, key.meaning)),
            None => keys.push_str(&format!("- **`{}`** (table) — {}", key.name, key.meaning)),
        }
        if !key.why.is_empty() {
            keys.push_str(&format!("\n\n  {}", key.why.replace("\n\n", "\n\n  ")));
        }
        keys.push_str("\n\n");
    }
    let has_values = T::KEYS.iter().any(|k| toml_value(&defaults[k.name]).is_some());
    let block = if has_values { format!("```toml\n{toml_block}```\n\n") } else { String::new() };
    format!("## {}\n\n{}\n\n{block}{keys}", T::TITLE, T::USED_BY)
}

/// Every key `T` serialises is listed once in `T::KEYS` and no listed key is missing from it: what
/// the docs are rendered from matches the type (the docs keep the table's order). And the
/// defaults validate (what `Validated::default` relies on).
/// The largest settings file sdfm reads (1 MiB; real ones are a few kB).
pub const MAX_SETTINGS_BYTES: u64 = 1 << 20;

pub fn check_keys<T: Settings>() -> std::result::Result<(), String> {
    T::default().validate().map_err(|e| format!("{}: the defaults do not validate: {e}", T::TITLE))?;
    let mut listed: Vec<&str> = T::KEYS.iter().map(|k| k.name).collect();
    listed.sort_unstable();
    let mut serialised = serialised_keys(&T::default());
    serialised.sort_unstable();
    if listed != serialised.iter().map(String::as_str).collect::<Vec<_>>() {
        return Err(format!("{}: KEYS lists {listed:?}, the type serialises {serialised:?}", T::TITLE));
    }
    Ok(())
}

/// Renders the reference from its sections (each made by [`section`]).
pub fn markdown(sections: &[String]) -> String {
    let intro = "# Configuration reference\n\n\
        Generated from the configuration types (`native/core/src/settings.rs` and each type's `KEYS`); \
        `sdfm config reference > docs/config.md` rewrites it, and a test fails when the two differ. \
        Every file may leave keys out (they take the defaults below); a key a type does not have is an \
        error naming the file. Files are TOML, or JSON where the command says so; CLI flags and Python \
        dicts override single keys on top, and the result is validated once.\n\n";
    let mut out = String::from(intro);
    for s in sections {
        out.push_str(s.trim_end());
        out.push_str("\n\n");
    }
    out.trim_end().to_string() + "\n"
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Inner {
        width: usize,
    }

    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Outer {
        steps: usize,
        rate: f64,
        inner: Inner,
    }

    impl Default for Inner {
        fn default() -> Self {
            Inner { width: 4 }
        }
    }

    impl Default for Outer {
        fn default() -> Self {
            Outer { steps: 10, rate: 1e-4, inner: Inner::default() }
        }
    }

    impl Settings for Outer {
        const TITLE: &'static str = "Outer";
        const USED_BY: &'static str = "tests";
        const KEYS: &'static [Key] = &[
            Key { name: "steps", meaning: "Steps.", why: "" },
            Key { name: "rate", meaning: "Rate.", why: "Why: measured." },
            Key { name: "inner", meaning: "The inner table.", why: "" },
        ];
        fn validate(&self) -> Result<()> {
            if self.steps == 0 {
                return Err(Error::invalid("steps", self.steps, "must be at least 1"));
            }
            Ok(())
        }
    }

    #[test]
    fn files_overrides_and_one_validate() {
        let dir = tempfile::tempdir().unwrap();
        let toml_path = dir.path().join("c.toml");
        std::fs::write(&toml_path, "steps = 3\n[inner]\nwidth = 7\n").unwrap();
        assert_eq!(Outer::from_file(&toml_path).unwrap(), Outer { steps: 3, rate: 1e-4, inner: Inner { width: 7 } });
        let json_path = dir.path().join("c.json");
        std::fs::write(&json_path, r#"{"rate": 0.5}"#).unwrap();
        assert_eq!(Outer::from_file(&json_path).unwrap().rate, 0.5);
        // A flag laid over a nested table keeps the table's other keys; a bad value is caught once, after the overrides.
        let o = Overrides::new().set("inner.width", Some(9)).set("rate", None::<f64>).into_value();
        assert_eq!(Outer::load(Some(&toml_path), &o).unwrap(), Outer { steps: 3, rate: 1e-4, inner: Inner { width: 9 } });
        std::fs::write(&toml_path, "steps = 0\n").unwrap();
        assert!(Outer::from_file(&toml_path).is_err());
        assert_eq!(Outer::load(Some(&toml_path), &Overrides::new().set("steps", Some(2)).into_value()).unwrap().steps, 2);
        std::fs::write(&toml_path, "stepz = 1\n").unwrap();
        let err = Outer::from_file(&toml_path).unwrap_err().to_string();
        assert!(err.contains("c.toml") && err.contains("stepz"), "{err}");
        let err = Outer::default().with_overrides(&serde_json::json!({"rate": 0.5, "steps": "many"})).unwrap_err().to_string();
        assert!(err.starts_with("invalid steps = \"many\""), "{err}");
    }

    #[test]
    fn a_huge_or_irregular_settings_file_is_refused_before_it_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let big = dir.path().join("big.toml");
        std::fs::File::create(&big).unwrap().set_len(2 << 30).unwrap();
        let err = Outer::from_file(&big).unwrap_err().to_string();
        assert!(err.contains("big.toml") && err.contains("more than the 1048576"), "{err}");
        let err = Outer::from_file(dir.path()).unwrap_err().to_string();
        assert!(err.contains("not a regular file"), "{err}");
    }

    #[test]
    fn the_section_lists_every_default_as_toml_that_reads_back() {
        check_keys::<Outer>().unwrap();
        let s = section::<Outer>(None);
        let block = s.split("```toml\n").nth(1).unwrap().split("```").next().unwrap();
        assert_eq!(toml::from_str::<Outer>(block).unwrap(), Outer::default());
        assert!(s.contains("- **`rate`** = `0.0001` — Rate.\n\n  Why: measured."), "{s}");
        assert!(s.contains("- **`inner`** (table)"), "{s}");
    }
}
