//! Target addresses, restricted to loopback: the URL's host is resolved once, every address
//! it resolves to must be in 127.0.0.0/8 or be ::1, and requests then go to that checked
//! address (never re-resolved), so a name cannot later point the generator elsewhere.

use crate::LoadError;
use hyper::Uri;
use std::net::{SocketAddr, ToSocketAddrs};

/// A checked loopback HTTP endpoint.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    /// The address requests are sent to.
    pub addr: SocketAddr,
    /// The `Host` header value (the URL's authority as given).
    pub authority: String,
}

impl Endpoint {
    /// Parses `http://HOST:PORT` and refuses any host that is not loopback.
    pub fn parse(url: &str) -> Result<Self, LoadError> {
        let bad = |reason: &str| LoadError::BadTarget {
            url: url.to_string(),
            reason: reason.to_string(),
        };
        let uri: Uri = url
            .parse()
            .map_err(|e: hyper::http::uri::InvalidUri| bad(&e.to_string()))?;
        if uri.scheme_str() != Some("http") {
            return Err(bad("only http:// targets are supported"));
        }
        if uri.path_and_query().is_some_and(|p| p.as_str() != "/") {
            return Err(bad("give the path with --path, not in the target"));
        }
        let authority = uri.authority().ok_or_else(|| bad("no host"))?;
        let host = authority
            .host()
            .trim_start_matches('[')
            .trim_end_matches(']');
        let port = authority.port_u16().unwrap_or(80);
        let addrs: Vec<SocketAddr> = (host, port)
            .to_socket_addrs()
            .map_err(|e| bad(&format!("cannot resolve: {e}")))?
            .collect();
        if let Some(outside) = addrs.iter().find(|a| !a.ip().is_loopback()) {
            return Err(LoadError::NotLoopback {
                url: url.to_string(),
                addr: outside.ip(),
            });
        }
        let addr = *addrs.first().ok_or_else(|| bad("resolves to no address"))?;
        Ok(Self {
            addr,
            authority: authority.as_str().to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_the_whole_loopback_range_and_ipv6_loopback() {
        for (url, want) in [
            ("http://127.0.0.1:8080", "127.0.0.1:8080"),
            ("http://127.3.2.1:9", "127.3.2.1:9"),
            ("http://[::1]:50051", "[::1]:50051"),
            ("http://127.0.0.1", "127.0.0.1:80"),
        ] {
            let e = Endpoint::parse(url).unwrap();
            assert_eq!(e.addr.to_string(), want, "{url}");
        }
        let local = Endpoint::parse("http://localhost:8080").unwrap();
        assert!(local.addr.ip().is_loopback());
        assert_eq!(local.authority, "localhost:8080");
    }

    #[test]
    fn refuses_every_non_loopback_address() {
        for url in [
            "http://10.0.0.1:8080",
            "http://192.168.1.10:8080",
            "http://172.16.0.1",
            "http://8.8.8.8:80",
            "http://0.0.0.0:8080",
            "http://[::2]:8080",
            "http://[::ffff:127.0.0.1]:8080",
            "http://[fe80::1]:8080",
        ] {
            match Endpoint::parse(url) {
                Err(LoadError::NotLoopback { .. }) => {}
                other => panic!("{url}: expected NotLoopback, got {other:?}"),
            }
        }
    }

    #[test]
    fn refuses_other_schemes_and_paths() {
        for url in [
            "https://127.0.0.1:8443",
            "127.0.0.1:8080",
            "http://127.0.0.1:8080/v1/complete",
        ] {
            assert!(
                matches!(Endpoint::parse(url), Err(LoadError::BadTarget { .. })),
                "{url}"
            );
        }
    }
}
