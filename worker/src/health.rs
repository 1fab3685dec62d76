//! `worker health --connect URL`: asks a learner's grpc.health.v1 service whether its
//! rollout service is SERVING (exit 0) or not (exit 1, saying why), for container
//! health checks and scripts: the same endpoint and TLS options as `--connect`.

use std::time::Duration;

use anyhow::{Context, Result, bail};
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;

use crate::connect::ClientTls;
use crate::endpoint::endpoint;

/// The rollout service's name in the health service (`package.Service`).
const ROLLOUT_SERVICE: &str = "metapolicy.v1.Rollout";

pub fn run(url: &str, tls: &ClientTls) -> Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    runtime.block_on(async {
        let channel = endpoint(url, tls, None, false)?
            .timeout(Duration::from_secs(5))
            .connect()
            .await
            .with_context(|| format!("no learner answers at {}", url))?;
        let response = HealthClient::new(channel)
            .check(HealthCheckRequest {
                service: ROLLOUT_SERVICE.into(),
            })
            .await
            .with_context(|| format!("the learner at {} has no health service", url))?;
        match response.into_inner().status() {
            ServingStatus::Serving => {
                println!("SERVING");
                Ok(())
            }
            other => bail!(
                "the learner at {} is {} (its run is not taking workers)",
                url,
                other.as_str_name()
            ),
        }
    })
}
