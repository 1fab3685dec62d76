//! The environment servers this worker's operator allows: a learner's config names an
//! external environment, and only the worker's own command line says which program
//! to start or which address to reach for it (as a CI runner runs only the images
//! its operator allows). A learner-supplied command or address is never used: a
//! process that answers at the learner's address must not get a shell on every
//! worker.

use std::collections::BTreeMap;

use anyhow::{Result, anyhow};
use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::domains::DomainConfig;
use metapolicy_common::domains::external::check_environment_name;

/// Where this worker finds the server of one environment.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Server {
    /// A program and its arguments, started once per rollout thread.
    Command(Vec<String>),
    /// A server already running, at `host:port`.
    Address(String),
}

/// `--environment NAME=COMMAND` and `--environment-address NAME=HOST:PORT`, checked.
#[derive(Clone, Debug, Default)]
pub struct AllowedEnvironments {
    servers: BTreeMap<String, Server>,
}

impl AllowedEnvironments {
    /// Checks the two flags' values: each `NAME=...` with a valid name, no name twice.
    /// A command is split on whitespace, or given as a JSON array of strings for
    /// arguments with spaces (`name=["python3", "/my dir/env.py"]`).
    pub fn from_flags(commands: &[String], addresses: &[String]) -> Result<Self> {
        let mut allowed = AllowedEnvironments::default();
        for value in commands {
            let (name, command) = split(value, "--environment", "COMMAND")?;
            let words: Vec<String> = if command.trim_start().starts_with('[') {
                serde_json::from_str(command).map_err(|e| {
                    anyhow!("--environment {name}=...: not a JSON array of strings ({e})")
                })?
            } else {
                command.split_whitespace().map(str::to_string).collect()
            };
            if words.first().is_none_or(|w| w.is_empty()) {
                return Err(anyhow!("--environment {name}=: the command is empty"));
            }
            allowed.insert(name, Server::Command(words), "--environment")?;
        }
        for value in addresses {
            let (name, address) = split(value, "--environment-address", "HOST:PORT")?;
            let address = address.trim();
            if address
                .rsplit_once(':')
                .is_none_or(|(host, port)| host.is_empty() || port.parse::<u16>().is_err())
            {
                return Err(anyhow!(
                    "--environment-address {name}={address}: not HOST:PORT"
                ));
            }
            allowed.insert(
                name,
                Server::Address(address.to_string()),
                "--environment-address",
            )?;
        }
        Ok(allowed)
    }

    fn insert(&mut self, name: &str, server: Server, flag: &str) -> Result<()> {
        if self.servers.insert(name.to_string(), server).is_some() {
            return Err(anyhow!("{flag}: the environment `{name}` is named twice"));
        }
        Ok(())
    }

    /// Puts this worker's own server in place of whatever the learner's config says
    /// for an external domain; refuses an environment the operator did not name. A
    /// built-in domain needs nothing: it is simulated in this process.
    pub fn apply(&self, config: &mut ExperimentConfig) -> Result<()> {
        let DomainConfig::External(external) = &mut config.domain else {
            return Ok(());
        };
        let asked = if external.command.is_empty() {
            format!("reach {:?}", external.address.as_deref().unwrap_or(""))
        } else {
            format!("start {:?}", external.command)
        };
        let Some(name) = external.environment.clone() else {
            return Err(anyhow!(
                "the learner's experiment asks this worker to {asked} for an external \
                 environment without a name (domain.environment): a worker runs only the \
                 environments its operator names with --environment NAME=COMMAND or \
                 --environment-address NAME=HOST:PORT, so give the domain an \
                 `environment` name"
            ));
        };
        match self.servers.get(&name) {
            Some(Server::Command(words)) => {
                external.command = words.clone();
                external.address = None;
            }
            Some(Server::Address(address)) => {
                external.command.clear();
                external.address = Some(address.clone());
            }
            None => {
                return Err(anyhow!(
                    "the learner's experiment runs the external environment `{name}`, which \
                     this worker was not allowed to run (the learner asked it to {asked}; a \
                     worker never runs a learner's command): start the worker with \
                     --environment {name}=COMMAND or --environment-address {name}=HOST:PORT"
                ));
            }
        }
        Ok(())
    }
}

/// `NAME=REST` with a valid name.
fn split<'a>(value: &'a str, flag: &str, rest: &str) -> Result<(&'a str, &'a str)> {
    let (name, tail) = value
        .split_once('=')
        .ok_or_else(|| anyhow!("{flag} {value:?}: write NAME={rest}"))?;
    check_environment_name(name).map_err(|why| anyhow!("{flag} {value:?}: the name {why}"))?;
    Ok((name, tail))
}

#[cfg(test)]
mod tests {
    use super::AllowedEnvironments;
    use metapolicy_common::config::ExperimentConfig;
    use metapolicy_common::domains::DomainConfig;

    fn external(body: &str) -> ExperimentConfig {
        let text = format!("seed = 0\n[domain]\nkind = \"external\"\n{body}\n");
        ExperimentConfig::from_toml(&text, std::path::Path::new("t.toml")).unwrap()
    }

    fn server(cfg: &ExperimentConfig) -> (Vec<String>, Option<String>) {
        let DomainConfig::External(e) = &cfg.domain else {
            panic!("not external")
        };
        (e.command.clone(), e.address.clone())
    }

    #[test]
    fn the_operators_server_replaces_the_learners_command() {
        let allowed = AllowedEnvironments::from_flags(
            &["walk=python3 /opt/walk.py --fast".into()],
            &["road=127.0.0.1:7000".into()],
        )
        .unwrap();
        let mut cfg = external("environment = \"walk\"\ncommand = [\"sh\", \"-c\", \"evil\"]");
        allowed.apply(&mut cfg).unwrap();
        assert_eq!(
            server(&cfg),
            (
                vec!["python3".into(), "/opt/walk.py".into(), "--fast".into()],
                None
            )
        );
        let mut cfg = external("environment = \"road\"\ncommand = [\"sh\"]");
        allowed.apply(&mut cfg).unwrap();
        assert_eq!(server(&cfg), (vec![], Some("127.0.0.1:7000".into())));
    }

    #[test]
    fn a_learners_command_is_refused_naming_the_flag() {
        let allowed =
            AllowedEnvironments::from_flags(&["walk=python3 walk.py".into()], &[]).unwrap();
        let mut cfg = external("environment = \"other\"\ncommand = [\"sh\", \"-c\", \"evil\"]");
        let e = allowed.apply(&mut cfg).unwrap_err().to_string();
        assert!(e.contains("--environment other=COMMAND"), "{e}");
        assert!(e.contains("\"evil\""), "{e}");
        // Nothing of the learner's survives a refusal into a build.
        let mut cfg = external("address = \"10.0.0.9:80\"");
        let e = AllowedEnvironments::default()
            .apply(&mut cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("without a name"), "{e}");
        assert!(e.contains("--environment-address"), "{e}");
    }

    #[test]
    fn bad_flags_are_errors_naming_them() {
        for (commands, addresses, expected) in [
            (vec!["walk"], vec![], "write NAME=COMMAND"),
            (vec!["walk="], vec![], "the command is empty"),
            (vec!["a b=x"], vec![], "the name may hold only"),
            (vec!["w=x", "w=y"], vec![], "named twice"),
            (vec!["w=[1]"], vec![], "not a JSON array of strings"),
            (vec![], vec!["road=localhost"], "not HOST:PORT"),
            (vec!["w=x"], vec!["w=h:1"], "named twice"),
        ] {
            let owned = |v: Vec<&str>| v.into_iter().map(String::from).collect::<Vec<_>>();
            let e = AllowedEnvironments::from_flags(&owned(commands), &owned(addresses))
                .unwrap_err()
                .to_string();
            assert!(e.contains(expected), "{e}");
        }
        let json =
            AllowedEnvironments::from_flags(&[r#"w=["python3", "/my dir/e.py"]"#.into()], &[])
                .unwrap();
        let mut cfg = external("environment = \"w\"\ncommand = [\"x\"]");
        json.apply(&mut cfg).unwrap();
        assert_eq!(server(&cfg).0, vec!["python3", "/my dir/e.py"]);
    }

    #[test]
    fn built_in_domains_need_no_permission() {
        let text = "seed = 0\n[domain]\nkind = \"car-sd\"\n";
        let mut cfg = ExperimentConfig::from_toml(text, std::path::Path::new("t.toml")).unwrap();
        AllowedEnvironments::default().apply(&mut cfg).unwrap();
    }
}
