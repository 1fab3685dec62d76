//! Changes to a config file from the command line (`--seed N`, `--set KEY=VALUE`,
//! `--run-dir DIR`), applied to the file's TOML before it is read, so an override is
//! typed, checked and resolved exactly like the file's own value, and the resolved
//! `config.toml` a run writes holds it.

use std::path::PathBuf;

use crate::{Error, Result};

/// Command-line changes to one config.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overrides {
    /// `--seed N`: the run's seed.
    pub seed: Option<u64>,
    /// `--set KEY=VALUE`, in order: a dotted key and its value as TOML (a bare word
    /// that is not TOML is taken as a string: `--set domain.kind=car-sd`).
    pub set: Vec<(String, toml::Value)>,
    /// `--run-dir DIR`: the run directory (relative to the current directory).
    pub run_dir: Option<PathBuf>,
}

impl Overrides {
    /// Parses one `--set` argument.
    pub fn parse_set(arg: &str) -> Result<(String, toml::Value)> {
        let bad = |message: String| Error::invalid(format!("--set {arg}"), message);
        let (key, value) = arg
            .split_once('=')
            .ok_or_else(|| bad("expected KEY=VALUE, e.g. train.iterations=10".into()))?;
        let key = key.trim();
        if key.is_empty()
            || key
                .split('.')
                .any(|part| part.is_empty() || !part.chars().all(is_key_char))
        {
            return Err(bad(format!(
                "`{key}` is not a dotted key (letters, digits, `_` and `-` between dots)"
            )));
        }
        let value = value.trim();
        let parsed = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        Ok((key.to_string(), parsed))
    }

    pub fn is_empty(&self) -> bool {
        self.seed.is_none() && self.set.is_empty() && self.run_dir.is_none()
    }

    /// The overrides as (what the command line said, key path, value), in order.
    fn edits(&self) -> Result<Vec<(String, Vec<&str>, toml::Value)>> {
        let mut edits = Vec::new();
        if let Some(seed) = self.seed {
            // A TOML integer is 64-bit signed: a config file cannot hold more either.
            let value = i64::try_from(seed).map_err(|_| {
                Error::invalid(
                    format!("--seed {seed}"),
                    format!("a seed is at most {}", i64::MAX),
                )
            })?;
            edits.push((format!("--seed {seed}"), vec!["seed"], value.into()));
        }
        for (key, value) in &self.set {
            // A secret given on the command line stays out of error messages.
            let shown = if key.ends_with("token") {
                "<redacted>".to_string()
            } else {
                value.to_string()
            };
            edits.push((
                format!("--set {key}={shown}"),
                key.split('.').collect(),
                value.clone(),
            ));
        }
        if let Some(dir) = &self.run_dir {
            edits.push((
                format!("--run-dir {}", dir.display()),
                vec!["run", "dir"],
                toml::Value::String(dir.to_string_lossy().into_owned()),
            ));
        }
        Ok(edits)
    }

    /// Applies the overrides to a config's table one by one; `check` reads the table
    /// after each, so an override the config cannot take is named in the error.
    pub(super) fn apply(
        &self,
        table: &mut toml::Table,
        check: impl Fn(&toml::Table) -> std::result::Result<(), String>,
    ) -> Result<()> {
        for (said, path, value) in self.edits()? {
            set_path(table, &path, value).map_err(|m| Error::invalid(&said, m))?;
            check(table).map_err(|m| Error::invalid(&said, m))?;
        }
        Ok(())
    }
}

fn is_key_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_' || c == '-'
}

/// Sets `path` in `table`, making the tables on the way.
fn set_path(
    table: &mut toml::Table,
    path: &[&str],
    value: toml::Value,
) -> std::result::Result<(), String> {
    let (last, parents) = path.split_last().expect("a key has a part");
    let mut here = table;
    for (depth, part) in parents.iter().enumerate() {
        let entry = here
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        here = match entry {
            toml::Value::Table(t) => t,
            other => {
                return Err(format!(
                    "`{}` holds a value ({}), not a section",
                    path[..=depth].join("."),
                    other.type_str()
                ));
            }
        };
    }
    here.insert(last.to_string(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_arguments_parse_as_toml_values_or_bare_strings() {
        let (k, v) = Overrides::parse_set("train.iterations=10").unwrap();
        assert_eq!(
            (k.as_str(), v),
            ("train.iterations", toml::Value::Integer(10))
        );
        let (_, v) = Overrides::parse_set("trpo.step_size = 0.01").unwrap();
        assert_eq!(v, toml::Value::Float(0.01));
        let (_, v) = Overrides::parse_set("domain.kind=car-sd").unwrap();
        assert_eq!(v, toml::Value::String("car-sd".into()));
        let (_, v) = Overrides::parse_set("train.hidden_sizes=[64, 64]").unwrap();
        assert_eq!(v.as_array().map(Vec::len), Some(2));
        for bad in ["train.iterations", "=3", "train..x=1", "a b=1"] {
            let e = Overrides::parse_set(bad).unwrap_err().to_string();
            assert!(e.contains(&format!("--set {bad}")), "{bad}: {e}");
        }
    }

    #[test]
    fn a_seed_past_what_toml_holds_is_refused_not_clamped() {
        let o = Overrides {
            seed: Some(u64::MAX),
            ..Overrides::default()
        };
        let e = o.apply(&mut toml::Table::new(), |_| Ok(())).unwrap_err();
        assert!(e.to_string().contains("a seed is at most"), "{e}");
    }

    #[test]
    fn a_dotted_key_makes_its_sections_and_refuses_to_go_through_a_value() {
        let mut table: toml::Table = toml::from_str("seed = 1\n[train]\niterations = 5\n").unwrap();
        set_path(&mut table, &["trpo", "step_size"], toml::Value::Float(0.01)).unwrap();
        assert_eq!(table["trpo"]["step_size"].as_float(), Some(0.01));
        let e = set_path(&mut table, &["train", "iterations", "x"], 1.into()).unwrap_err();
        assert!(
            e.contains("`train.iterations` holds a value (integer)"),
            "{e}"
        );
    }
}
