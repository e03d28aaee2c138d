//! The kind registry: `kind = "..."` in an experiment file to a constructed plugin.

use crate::{Classifier, Clusterer, ConfigError, DatasetSource, PlaneDetector, PoseSource, ProposalGenerator};
use std::collections::BTreeMap;

/// A constructed plugin and its fully resolved parameters (defaults filled in), which the
/// runner writes to the run directory's `config.toml`.
pub struct Built<T: ?Sized> {
    /// The plugin.
    pub plugin: Box<T>,
    /// Its parameters as they will be used, `kind` included.
    pub resolved: toml::Table,
    /// The Rust type its parameters were read into (`std::any::type_name`), where the factory
    /// knows it (every [`factory`] does): what the generated configuration reference reads
    /// the keys' documentation from.
    pub params_type: Option<&'static str>,
}

/// Builds a plugin from its section of the experiment file. The first argument is the
/// section's dotted path (for error messages), the second the section's table with `kind`
/// removed.
pub type Factory<T> = Box<dyn Fn(&str, &toml::Value) -> Result<Built<T>, ConfigError> + Send + Sync>;

/// The kinds registered for one extension point.
pub struct KindRegistry<T: ?Sized> {
    factories: BTreeMap<String, Factory<T>>,
}

impl<T: ?Sized> Default for KindRegistry<T> {
    fn default() -> Self {
        Self { factories: BTreeMap::new() }
    }
}

impl<T: ?Sized> KindRegistry<T> {
    /// Register `factory` under `kind`, replacing any earlier one of that name (so a user can
    /// override a built-in).
    pub fn register(&mut self, kind: &str, factory: Factory<T>) {
        self.factories.insert(kind.to_string(), factory);
    }

    /// The registered kinds, sorted.
    pub fn kinds(&self) -> Vec<&str> {
        self.factories.keys().map(String::as_str).collect()
    }

    /// The registered kind `name` is most likely a misspelling of (`meanshift` for
    /// `mean_shift`), when one is close enough.
    fn closest_kind(&self, name: &str) -> Option<&str> {
        crate::config::closest(name, self.kinds())
    }

    /// Build the plugin named by `section.kind`.
    ///
    /// Its parameters are either the section's other keys, or the subtable named after the
    /// kind (`[planes.hough]`), not both. Subtables named after other registered kinds are
    /// checked as well and kept for when the kind is switched (`--set planes.kind=ransac`).
    /// The resolved table has `kind`, the active kind's resolved parameters in its subtable,
    /// and the other kinds' subtables as given.
    pub fn build(&self, section: &str, table: &toml::Value) -> Result<Built<T>, ConfigError> {
        let kind_field = format!("{section}.kind");
        let known = self.kinds().join(", ");
        let Some(t) = table.as_table() else {
            return Err(ConfigError::Invalid {
                field: section.into(),
                value: crate::config::show(table),
                expected: format!("a table with `kind = \"...\"` (one of {known})"),
            });
        };
        let kind = match t.get("kind") {
            Some(toml::Value::String(k)) => k.clone(),
            Some(other) => {
                return Err(ConfigError::Invalid {
                    field: kind_field,
                    value: other.to_string(),
                    expected: format!("a string, one of {known}"),
                });
            }
            None => return Err(ConfigError::Missing { field: kind_field, expected: format!("one of {known}") }),
        };
        let factory = self.factories.get(&kind).ok_or_else(|| ConfigError::UnknownKind {
            field: kind_field,
            value: kind.clone(),
            known: known.clone(),
        })?;
        let is_kind_table = |k: &str, v: &toml::Value| v.is_table() && self.factories.contains_key(k);
        let mut top = t.clone();
        top.remove("kind");
        top.retain(|k, v| !is_kind_table(k, v));
        let others: toml::Table =
            t.iter().filter(|(k, v)| *k != &kind && is_kind_table(k, v)).map(|(k, v)| (k.clone(), v.clone())).collect();
        // A table named almost like a kind is a misspelt kind subtable (`[clusterer.meanshift]`):
        // say so, instead of reporting it as a parameter in the wrong place.
        for (key, value) in &top {
            if let (true, Some(near)) = (value.is_table(), self.closest_kind(key)) {
                return Err(ConfigError::Invalid {
                    field: format!("{section}.{key}"),
                    value: crate::config::show(value),
                    expected: format!("the subtable of a kind: did you mean [{section}.{near}]? (kinds here: {known})"),
                });
            }
        }
        let (params_section, params) = match t.get(&kind) {
            Some(sub @ toml::Value::Table(_)) => {
                if let Some(key) = top.keys().next() {
                    return Err(ConfigError::Invalid {
                        field: format!("{section}.{key}"),
                        value: crate::config::show(&top[key]),
                        expected: format!(
                            "parameters of `{kind}` either directly in [{section}] or in [{section}.{kind}], not both"
                        ),
                    });
                }
                (format!("{section}.{kind}"), sub.clone())
            }
            _ => (section.to_string(), toml::Value::Table(top)),
        };
        // The other kinds' tables are checked too: a typo there would otherwise surface only
        // when someone switches to that kind.
        for (other, table) in &others {
            if let Some(f) = self.factories.get(other) {
                f(&format!("{section}.{other}"), table)?;
            }
        }
        let built = factory(&params_section, &params)?;
        let mut resolved = others;
        resolved.insert("kind".into(), toml::Value::String(kind.clone()));
        resolved.insert(kind, toml::Value::Table(built.resolved));
        Ok(Built { plugin: built.plugin, resolved, params_type: built.params_type })
    }
}

/// Every extension point's registry.
#[derive(Default)]
pub struct Registry {
    /// `[dataset]`.
    pub datasets: KindRegistry<dyn DatasetSource>,
    /// `[poses]`.
    pub pose_sources: KindRegistry<dyn PoseSource>,
    /// `[planes]`.
    pub plane_detectors: KindRegistry<dyn PlaneDetector>,
    /// `[clusterer]`.
    pub clusterers: KindRegistry<dyn Clusterer>,
    /// `[proposals]`.
    pub proposal_generators: KindRegistry<dyn ProposalGenerator>,
    /// `[classifier]`.
    pub classifiers: KindRegistry<dyn Classifier>,
}

/// Make a [`Factory`] from a parameter type and a constructor. `P` is deserialised with
/// [`crate::parse_params`] (so unknown keys and wrong types name their field), then `make`
/// validates and builds. The resolved table is `P` serialised back.
pub fn factory<T: ?Sized + 'static, P>(
    make: impl Fn(&str, P) -> Result<Box<T>, ConfigError> + Send + Sync + 'static,
) -> Factory<T>
where
    P: serde::de::DeserializeOwned + serde::Serialize,
{
    Box::new(move |section, value| {
        let params: P = crate::parse_params(section, value)?;
        let resolved = toml::Table::try_from(&params).map_err(|e| ConfigError::Invalid {
            field: section.into(),
            value: "?".into(),
            expected: format!("parameters that serialise to TOML ({e})"),
        })?;
        Ok(Built { plugin: make(section, params)?, resolved, params_type: Some(std::any::type_name::<P>()) })
    })
}
