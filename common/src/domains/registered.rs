//! Domains defined outside this crate: a program registers a factory under a name
//! ([`register`]) and its configs say `[domain] kind = "registered"`, `name = ...`,
//! with the domain's own settings under `[domain.settings]`. Everything that builds a
//! domain from a config (training, local workers, evaluation, the baselines) then
//! builds it. `examples/corridor/` is such a program.
//!
//! The registry is per process: a remote `worker --connect` knows only the domains
//! of its own build, so a registered domain runs on local workers (or on workers of
//! a program that registers it too).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, OnceLock};

use serde::{Deserialize, Serialize};

use super::Domain;
use crate::{Error, Result};

/// Makes a domain from its config's `[domain.settings]`; an error names the setting.
pub type DomainFactory = Arc<dyn Fn(&toml::Table) -> Result<Box<dyn Domain>> + Send + Sync>;

fn registry() -> &'static Mutex<BTreeMap<String, DomainFactory>> {
    static REGISTRY: OnceLock<Mutex<BTreeMap<String, DomainFactory>>> = OnceLock::new();
    REGISTRY.get_or_init(Default::default)
}

/// Makes `factory` the domain of configs naming `name` (replacing an earlier one).
pub fn register(
    name: impl Into<String>,
    factory: impl Fn(&toml::Table) -> Result<Box<dyn Domain>> + Send + Sync + 'static,
) {
    registry()
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .insert(name.into(), Arc::new(factory));
}

/// `[domain] kind = "registered"`: a domain some program registered.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegisteredConfig {
    /// The name it was registered under.
    pub name: String,
    /// Its own settings, passed to its factory as they are.
    #[serde(default)]
    pub settings: toml::Table,
}

impl RegisteredConfig {
    pub fn validate(&self, key: &str) -> Result<()> {
        if self.name.is_empty() {
            return Err(Error::invalid(
                format!("{key}.name"),
                "must name a registered domain",
            ));
        }
        Ok(())
    }

    pub fn build(&self) -> Result<Box<dyn Domain>> {
        let factory = registry()
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&self.name)
            .cloned();
        let Some(factory) = factory else {
            let known: Vec<String> = registry()
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .keys()
                .cloned()
                .collect();
            return Err(Error::invalid(
                "domain.name",
                format!(
                    "no domain `{}` is registered in this program (registered: {}); a \
                     program that defines one calls metapolicy_common::domains::registered::register \
                     before it builds a config",
                    self.name,
                    if known.is_empty() {
                        "none".to_string()
                    } else {
                        known.join(", ")
                    }
                ),
            ));
        };
        factory(&self.settings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unregistered_name_is_an_error_naming_it() {
        let config = RegisteredConfig {
            name: "no-such-domain".into(),
            settings: toml::Table::new(),
        };
        let err = config.build().err().unwrap().to_string();
        assert!(
            err.contains("no domain `no-such-domain` is registered"),
            "{err}"
        );
        assert!(
            RegisteredConfig::default().validate("domain").is_err(),
            "an empty name"
        );
    }
}
