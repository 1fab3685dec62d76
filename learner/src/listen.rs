//! A server's TCP listener, bound on the tokio runtime it will be served on (the
//! rollout service and the metrics endpoint each run on a runtime of their own,
//! beside the synchronous training loop). Errors name the address.

use std::net::SocketAddr;

use crate::error::{Error, Result};

/// A bound listener, its runtime, and the address it got (port 0 resolved).
pub struct Bound {
    pub runtime: tokio::runtime::Runtime,
    pub listener: tokio::net::TcpListener,
    pub addr: SocketAddr,
}

/// Builds `runtime` and binds `addr` on it.
pub fn bind(addr: SocketAddr, mut runtime: tokio::runtime::Builder) -> Result<Bound> {
    let serving = |e: std::io::Error| Error::Serve {
        addr: addr.to_string(),
        source: Box::new(e),
    };
    let runtime = runtime.enable_all().build().map_err(serving)?;
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind(addr))
        .map_err(serving)?;
    let addr = listener.local_addr().map_err(serving)?;
    Ok(Bound {
        runtime,
        listener,
        addr,
    })
}
