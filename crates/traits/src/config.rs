//! Configuration errors and the helpers plugins use to turn TOML into checked parameters.

use serde::de::DeserializeOwned;

/// The candidate `name` is most likely a misspelling of (`meanshift` for `mean_shift`,
/// `min_plane_sise` for `min_plane_size`), or the one it abbreviates (`voxel` for
/// `voxel_size_m`), when one is close enough (strsim's normalised Damerau-Levenshtein, as clap
/// suggests subcommands).
pub fn closest<'a>(name: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let plain = |s: &str| s.to_lowercase().replace(['_', '-'], "");
    let n = plain(name);
    candidates
        .into_iter()
        .filter(|k| *k != name)
        .map(|k| {
            let p = plain(k);
            let prefix = n.len() >= 4 && p.starts_with(&n);
            (k, if prefix { 1.0 } else { strsim::normalized_damerau_levenshtein(&p, &n) })
        })
        .filter(|(_, sim)| *sim >= 0.75)
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| k)
}

/// "did you mean `x`? " for an unknown key whose last part is close to one of `allowed`
/// (a list of backticked names), else nothing.
fn did_you_mean(field: &str, allowed: &str) -> String {
    let last = field.rsplit('.').next().unwrap_or(field);
    let names = allowed.split('`').skip(1).step_by(2);
    closest(last, names).map_or(String::new(), |k| format!("did you mean `{k}`? "))
}

/// "did you mean \"x\"? " for an unknown kind close to one of `known` (comma separated).
fn did_you_mean_kind(value: &str, known: &str) -> String {
    closest(value, known.split(", ")).map_or(String::new(), |k| format!("did you mean \"{k}\"? "))
}

/// A configuration problem, naming the field (as a dotted path from the file's root), the
/// value found and what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A key the section does not know.
    #[error("unknown key `{}` (value {}); {}allowed keys here: {allowed}", cut(.field), cut(.value), did_you_mean(.field, .allowed))]
    UnknownKey {
        /// Dotted path of the key.
        field: String,
        /// Its value, as written.
        value: String,
        /// The keys that are allowed in this section.
        allowed: String,
    },
    /// A `kind` no plugin is registered under.
    #[error("`{}` = \"{}\" is not a known kind; {}known kinds: {known}", cut(.field), cut(.value), did_you_mean_kind(.value, .known))]
    UnknownKind {
        /// Dotted path of the `kind` key.
        field: String,
        /// The kind asked for.
        value: String,
        /// The registered kinds, comma separated.
        known: String,
    },
    /// A value of the wrong type or out of its allowed range.
    #[error("`{}` = {}: expected {expected}", cut(.field), cut(.value))]
    Invalid {
        /// Dotted path.
        field: String,
        /// The value, as written.
        value: String,
        /// What is allowed.
        expected: String,
    },
    /// A required key is missing.
    #[error("`{field}` is missing: expected {expected}")]
    Missing {
        /// Dotted path.
        field: String,
        /// What it should hold.
        expected: String,
    },
}

/// At most 120 characters of a key or value a user wrote, for messages: a 10 MB key is not
/// echoed whole.
fn cut(s: &str) -> String {
    const MAX: usize = 120;
    if s.chars().count() <= MAX {
        return s.to_string();
    }
    let head: String = s.chars().take(MAX).collect();
    format!("{head}... ({} bytes in all)", s.len())
}

impl ConfigError {
    /// The dotted path of the offending field.
    pub fn field(&self) -> &str {
        match self {
            Self::UnknownKey { field, .. }
            | Self::UnknownKind { field, .. }
            | Self::Invalid { field, .. }
            | Self::Missing { field, .. } => field,
        }
    }
}

fn join(prefix: &str, rest: &str) -> String {
    match (prefix.is_empty(), rest.is_empty()) {
        (true, _) => rest.to_string(),
        (_, true) => prefix.to_string(),
        _ => format!("{prefix}.{rest}"),
    }
}

fn lookup<'a>(root: &'a toml::Value, path: &str) -> Option<&'a toml::Value> {
    let mut v = root;
    for part in path.split('.').filter(|p| !p.is_empty()) {
        v = match v {
            toml::Value::Table(t) => t.get(part)?,
            toml::Value::Array(a) => a.get(part.parse::<usize>().ok()?)?,
            _ => return None,
        };
    }
    Some(v)
}

/// Render a TOML value as it would be written in a file.
pub fn show(v: &toml::Value) -> String {
    match v {
        toml::Value::Table(t) if t.is_empty() => "{}".into(),
        toml::Value::Table(_) => "{ ... }".into(),
        other => other.to_string(),
    }
}

/// Deserialise `value` (the table at dotted path `section`) into `T`, turning serde's
/// messages into [`ConfigError`]s that name the full path of the offending key and its value.
/// `T` should use `#[serde(deny_unknown_fields)]` so typos are refused.
pub fn parse_params<T: DeserializeOwned>(section: &str, value: &toml::Value) -> Result<T, ConfigError> {
    let mut track = serde_path_to_error::Track::new();
    let de = serde_path_to_error::Deserializer::new(value.clone(), &mut track);
    match T::deserialize(de) {
        Ok(t) => Ok(t),
        Err(err) => {
            let path = track.path().to_string();
            let path = if path == "?" || path == "." { String::new() } else { path };
            Err(classify(section, &path, value, &err.to_string()))
        }
    }
}

fn classify(section: &str, path: &str, root: &toml::Value, message: &str) -> ConfigError {
    // The TOML deserialiser appends "in `key`" lines; the path is reported separately.
    let message = message.lines().next().unwrap_or(message);
    // serde's messages: "unknown field `x`, expected one of `a`, `b`", "missing field `x`",
    // "invalid type: string \"a\", expected f32", "invalid value: ...".
    if let Some(rest) = message.strip_prefix("unknown field `") {
        let (name, tail) = rest.split_once('`').unwrap_or((rest, ""));
        // serde_path_to_error reports the unknown key itself as the last path segment.
        let parent = match path.rsplit_once('.') {
            Some((p, last)) if last == name => p.to_string(),
            None if path == name => String::new(),
            _ => path.to_string(),
        };
        let key_path = join(&parent, name);
        let value = lookup(root, &key_path).map_or_else(|| "?".into(), show);
        let allowed = tail
            .trim_start_matches(", ")
            .trim_start_matches("expected one of ")
            .trim_start_matches("expected ")
            .to_string();
        let allowed = if allowed.is_empty() { "none".into() } else { allowed };
        return ConfigError::UnknownKey { field: join(section, &key_path), value, allowed };
    }
    if let Some(rest) = message.strip_prefix("missing field `") {
        let name = rest.split('`').next().unwrap_or(rest);
        return ConfigError::Missing {
            field: join(section, &join(path, name)),
            expected: "a value (this key has no default)".into(),
        };
    }
    if let Some(rest) = message.strip_prefix("unknown variant `") {
        // Internally tagged enums (`kind = ...`) lose the path inside the table: find the
        // key whose value is the unknown variant.
        let (variant, tail) = rest.split_once('`').unwrap_or((rest, ""));
        let expected = tail.trim_start_matches(", expected ").lines().next().unwrap_or("").to_string();
        let key = lookup(root, path)
            .and_then(|v| v.as_table())
            .and_then(|t| t.iter().find(|(_, v)| v.as_str() == Some(variant)).map(|(k, _)| k.clone()));
        let field = match &key {
            Some(k) => join(section, &join(path, k)),
            None => join(section, path),
        };
        if key.as_deref() == Some("kind") || field.ends_with(".kind") || field == "kind" {
            return ConfigError::UnknownKind { field, value: variant.to_string(), known: expected };
        }
        // serde says "expected one of `a`, `b`" for several variants, "expected `a`" for one.
        let expected = match expected.strip_prefix("one of ") {
            Some(list) => format!("one of {list}"),
            None => expected,
        };
        return ConfigError::Invalid { field, value: format!("\"{variant}\""), expected };
    }
    let value = lookup(root, path).map_or_else(|| "?".into(), show);
    let expected = message.split_once(", expected ").map_or_else(|| message.to_string(), |(_, e)| e.to_string());
    let expected = match expected.as_str() {
        "u64" | "u32" | "usize" => "a non-negative integer".to_string(),
        "i64" | "i32" => "an integer".to_string(),
        "f64" | "f32" => "a number".to_string(),
        _ => expected,
    };
    ConfigError::Invalid { field: join(section, path), value, expected }
}

/// Range checks for validated parameters, each returning an error naming `field`.
pub mod check {
    use super::ConfigError;

    /// `value > 0`.
    pub fn positive(field: &str, value: f64) -> Result<(), ConfigError> {
        if value > 0.0 && value.is_finite() {
            Ok(())
        } else {
            Err(ConfigError::Invalid {
                field: field.into(),
                value: value.to_string(),
                expected: "a finite number > 0".into(),
            })
        }
    }

    /// `lo <= value <= hi`.
    pub fn in_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
        if value >= lo && value <= hi {
            Ok(())
        } else {
            Err(ConfigError::Invalid {
                field: field.into(),
                value: format!("{value:?}"),
                expected: format!("a number in [{lo}, {hi}]"),
            })
        }
    }

    /// `value >= min` for counts.
    pub fn at_least(field: &str, value: u64, min: u64) -> Result<(), ConfigError> {
        if value >= min {
            Ok(())
        } else {
            Err(ConfigError::Invalid {
                field: field.into(),
                value: value.to_string(),
                expected: format!("an integer >= {min}"),
            })
        }
    }

    /// `min <= value <= max` for counts and sizes: the upper bound keeps what is allocated
    /// from a parameter within memory and what is cast to a narrower integer exact.
    pub fn count(field: &str, value: u64, min: u64, max: u64) -> Result<(), ConfigError> {
        if (min..=max).contains(&value) {
            Ok(())
        } else {
            Err(ConfigError::Invalid {
                field: field.into(),
                value: value.to_string(),
                expected: format!("an integer from {min} to {max}"),
            })
        }
    }

    /// A physical length in metres within `[lo, hi]` (both > 0): a voxel of a picometre
    /// overflows the voxel keys, a kilometre one holds the whole scene.
    pub fn length_m(field: &str, value: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
        if value.is_finite() && value >= lo && value <= hi {
            Ok(())
        } else {
            Err(ConfigError::Invalid {
                field: field.into(),
                value: format!("{value:?}"),
                expected: format!("a length from {lo} m to {hi} m"),
            })
        }
    }

    /// A non-empty list.
    pub fn non_empty<T>(field: &str, values: &[T]) -> Result<(), ConfigError> {
        if values.is_empty() {
            Err(ConfigError::Invalid { field: field.into(), value: "[]".into(), expected: "a non-empty list".into() })
        } else {
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct P {
        radius_m: f32,
        #[serde(default)]
        inner: Inner,
    }
    #[derive(Debug, Default, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        #[serde(default)]
        count: u32,
    }

    fn val(s: &str) -> toml::Value {
        toml::Value::Table(toml::from_str(s).unwrap())
    }

    #[test]
    fn unknown_key_names_path_and_value() {
        let e = parse_params::<P>("clusterer", &val("radius_m = 1.0\nradus = 2")).unwrap_err();
        assert_eq!(e.field(), "clusterer.radus");
        let msg = e.to_string();
        assert!(msg.contains("radus") && msg.contains('2') && msg.contains("radius_m"), "{msg}");
        let e = parse_params::<P>("c", &val("radius_m = 1.0\n[inner]\ncont = 3")).unwrap_err();
        assert_eq!(e.field(), "c.inner.cont", "{e}");
    }

    /// A float where an integer goes names the key; a huge key is cut in the message.
    #[test]
    fn messages_name_the_key_and_cut_what_is_huge() {
        let e = parse_params::<P>("c", &val("radius_m = 1.0\ninner = { count = 1e30 }")).unwrap_err();
        assert_eq!(e.field(), "c.inner.count", "{e}");
        assert!(e.to_string().contains("c.inner.count") && e.to_string().contains("integer"), "{e}");
        let key = "k".repeat(10 << 20);
        let e = parse_params::<P>("c", &val(&format!("radius_m = 1.0\n{key} = 1"))).unwrap_err();
        let msg = e.to_string();
        assert!(msg.len() < 1000 && msg.contains("bytes in all"), "{} bytes", msg.len());
    }

    #[test]
    fn wrong_type_names_path_value_and_type() {
        let e = parse_params::<P>("clusterer", &val("radius_m = \"big\"")).unwrap_err();
        assert_eq!(e.field(), "clusterer.radius_m");
        assert!(e.to_string().contains("\"big\""), "{e}");
        let e = parse_params::<P>("c", &val("radius_m = 1.0\ninner = { count = -1 }")).unwrap_err();
        assert_eq!(e.field(), "c.inner.count", "{e}");
    }

    #[test]
    fn missing_key_is_named() {
        let e = parse_params::<P>("clusterer", &val("")).unwrap_err();
        assert_eq!(e.field(), "clusterer.radius_m", "{e}");
    }
}
