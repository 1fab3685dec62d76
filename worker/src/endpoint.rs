//! How a worker reaches its learner: the endpoint (plaintext or TLS, with the
//! worker's CA, client identity and server name), and what its connection errors
//! mean (which are final, and a hint for TLS on one side only).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use metapolicy_common::files::read_bounded;

/// TLS settings for reaching a learner at an https:// URL.
#[derive(Clone, Debug, Default)]
pub struct ClientTls {
    /// Trust this CA (PEM) for the learner's certificate; default: public roots.
    pub ca_cert: Option<PathBuf>,
    /// A client certificate and key (PEM), for a learner that asks for one.
    pub identity: Option<(PathBuf, PathBuf)>,
    /// The name to check the learner's certificate against; default: the URL's host.
    pub domain: Option<String>,
}

/// Errors that retrying cannot fix: the worker exits with them.
pub fn fatal(e: &anyhow::Error, url: &str) -> Option<anyhow::Error> {
    if let Some(refused) = e.downcast_ref::<crate::rollouts::Refused>() {
        return Some(anyhow!("{refused}"));
    }
    let Some(status) = e.downcast_ref::<tonic::Status>() else {
        return untrusted_certificate(e, url);
    };
    match status.code() {
        tonic::Code::Unauthenticated => Some(anyhow!(
            "the learner at {url} refused this worker: {}",
            metapolicy_proto::peer_text(status.message(), 500)
        )),
        tonic::Code::FailedPrecondition => Some(anyhow!(
            "the learner at {url} cannot work with this worker: {}",
            metapolicy_proto::peer_text(status.message(), 500)
        )),
        _ => untrusted_certificate(e, url),
    }
}

/// A learner whose certificate this worker does not trust: retrying cannot fix it.
fn untrusted_certificate(e: &anyhow::Error, url: &str) -> Option<anyhow::Error> {
    let text = format!("{e:#}");
    let lower = text.to_lowercase();
    (url.starts_with("https://")
        && (lower.contains("invalid peer certificate")
            || lower.contains("unknownissuer")
            || lower.contains("notvalidforname")
            || lower.contains("certificate not valid for name")))
    .then(|| {
        anyhow!(
            "the learner at {url} presented a certificate this worker does not trust ({}); pass the CA that signed it with --ca-cert, or its name with --tls-domain",
            text.chars().take(500).collect::<String>()
        )
    })
}

/// A hint for connection errors that usually mean TLS on one side only.
pub fn hint(e: &anyhow::Error, url: &str) -> &'static str {
    let text = format!("{e:#}").to_lowercase();
    let transport = e.downcast_ref::<tonic::Status>().is_none()
        || text.contains("connection")
        || text.contains("h2 protocol error")
        || text.contains("transport");
    if !transport {
        ""
    } else if url.starts_with("http://")
        && (text.contains("connection reset")
            || text.contains("connection closed")
            || text.contains("broken pipe")
            || text.contains("h2 protocol error")
            || text.contains("frame"))
    {
        // A learner at its connection limit also closes at once, with no message.
        " (if the learner serves TLS, connect to https://... and pass --ca-cert; \
         or it is at its connection limit: see its log)"
    } else if url.starts_with("https://")
        && (text.contains("corrupt message")
            || text.contains("invalid content type")
            || text.contains("tls")
            || text.contains("certificate"))
    {
        " (a TLS problem: is the learner serving TLS, and does --ca-cert hold the CA that signed its certificate?)"
    } else {
        ""
    }
}

/// Whether `url`'s host is this machine's loopback (`localhost`, 127.0.0.0/8, ::1):
/// the only place a token may go in plaintext without `--insecure`.
pub fn is_loopback(url: &str) -> bool {
    let Ok(uri) = url.parse::<tonic::codegen::http::Uri>() else {
        return false;
    };
    let Some(host) = uri.host() else {
        return false;
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host.eq_ignore_ascii_case("localhost")
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// The learner's endpoint, with TLS set up for an https:// URL. A token goes over
/// plaintext only to loopback, or beyond it with `insecure` (a private network its
/// operator trusts): whoever answers at the address would read it.
pub fn endpoint(
    url: &str,
    tls: &ClientTls,
    token: Option<&str>,
    insecure: bool,
) -> Result<tonic::transport::Endpoint> {
    if !(url.starts_with("http://") || url.starts_with("https://")) {
        return Err(anyhow!(
            "`{url}` is not a learner URL: write http://HOST:PORT or https://HOST:PORT"
        ));
    }
    if url.starts_with("http://") && token.is_some() && !insecure && !is_loopback(url) {
        return Err(anyhow!(
            "refusing to send the token in plaintext to `{url}`, which is not this \
             machine's loopback: connect to https://... (with --ca-cert for the learner's \
             CA), or pass --insecure on a private network you trust"
        ));
    }
    let mut endpoint = tonic::transport::Endpoint::from_shared(url.to_string())
        .with_context(|| format!("`{url}` is not a learner URL"))?
        .connect_timeout(Duration::from_secs(5))
        .http2_keep_alive_interval(Duration::from_secs(10))
        .keep_alive_timeout(Duration::from_secs(20));
    let wants_tls = tls.ca_cert.is_some() || tls.identity.is_some() || tls.domain.is_some();
    if url.starts_with("https://") {
        let mut config = tonic::transport::ClientTlsConfig::new();
        config = match &tls.ca_cert {
            Some(path) => config.ca_certificate(tonic::transport::Certificate::from_pem(
                pem_certificate(path, "--ca-cert")?,
            )),
            None => config.with_webpki_roots(),
        };
        if let Some((cert, key)) = &tls.identity {
            let cert = pem_certificate(cert, "--tls-cert")?;
            let key = read_bounded(key, "--tls-key")?;
            config = config.identity(tonic::transport::Identity::from_pem(cert, key));
        }
        if let Some(domain) = &tls.domain {
            config = config.domain_name(domain.clone());
        }
        endpoint = endpoint
            .tls_config(config)
            .context("setting up TLS (are --ca-cert, --tls-cert and --tls-key PEM files?)")?;
    } else if wants_tls {
        return Err(anyhow!(
            "TLS options were given but `{url}` is plaintext: connect to https://..."
        ));
    }
    Ok(endpoint)
}

/// A PEM file that holds at least one certificate (a private key passed by mistake
/// is named as such).
fn pem_certificate(path: &std::path::Path, option: &str) -> Result<Vec<u8>> {
    let bytes = read_bounded(path, option)?;
    let text = String::from_utf8_lossy(&bytes);
    if text.contains("-----BEGIN CERTIFICATE-----") {
        Ok(bytes)
    } else if text.contains("PRIVATE KEY-----") {
        Err(anyhow!(
            "{option} {} holds a private key, not a certificate",
            path.display()
        ))
    } else {
        Err(anyhow!(
            "{option} {} is not a PEM certificate (no BEGIN CERTIFICATE line)",
            path.display()
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::{ClientTls, endpoint, is_loopback};

    #[test]
    fn only_loopback_hosts_are_loopback() {
        for url in [
            "http://127.0.0.1:50051",
            "http://127.3.2.1:1",
            "http://localhost:50051",
            "http://LOCALHOST:1",
            "http://[::1]:50051",
        ] {
            assert!(is_loopback(url), "{url}");
        }
        for url in [
            "http://learner:50051",
            "http://10.0.0.1:50051",
            "http://[::2]:1",
            "http://localhost.evil.example:1",
            "http://128.0.0.1:1",
            "nonsense",
        ] {
            assert!(!is_loopback(url), "{url}");
        }
    }

    #[test]
    fn a_token_goes_in_plaintext_only_to_loopback_or_when_told() {
        let tls = ClientTls::default();
        let e = endpoint("http://learner:50051", &tls, Some("t"), false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--insecure") && e.contains("https://"), "{e}");
        assert!(endpoint("http://learner:50051", &tls, Some("t"), true).is_ok());
        assert!(endpoint("http://learner:50051", &tls, None, false).is_ok());
        assert!(endpoint("http://127.0.0.1:50051", &tls, Some("t"), false).is_ok());
    }
}
