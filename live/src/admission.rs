//! Who may open a connection (docs/design.md §6): a browser lets every web
//! page open a WebSocket to any address, 127.0.0.1 included, and the
//! protocol has no authentication, so the live server decides from the
//! handshake's `Origin` and `Host` headers before it completes.
//!
//! - **Origin.** A client that sends none (a native client: Foxglove's
//!   desktop app's native transport, Python's or Rust's clients) is served.
//!   A page is served only from an allowed origin: Foxglove's web app
//!   ([`FOXGLOVE_ORIGINS`]), pages loaded from files (`file://`), and what
//!   `[live] allowed_origins` adds (`"*"` allows any).
//! - **Host.** A browser names the host it resolved in `Host`; a page that
//!   reached us through a DNS name it controls (DNS rebinding) names that.
//!   Allowed: an IP address (the bound one; any, where the server is bound
//!   to every address), `localhost`, and what `[live] allowed_hosts` adds.
//!   A client that sends no `Host` (not a browser) is served.

use exohal_hal::LiveSection;
use std::net::{IpAddr, SocketAddr};

/// Origins served without being listed: Foxglove's web app, and pages
/// loaded from files (Chromium sends `file://` for them; Foxglove's
/// desktop app is such a page).
pub const FOXGLOVE_ORIGINS: [&str; 2] = ["https://app.foxglove.dev", "file://"];

/// Why a handshake was refused, as the client (HTTP 403) and the run's
/// summary are told.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum HandshakeRefusal {
    /// `Host` names neither this server's address nor an allowed host.
    #[error(
        "Host {0:?} is not this server's address or localhost (add it to [live] allowed_hosts)"
    )]
    Host(String),
    /// A page from an origin that is not allowed.
    #[error("a page of origin {0:?} may not connect (add it to [live] allowed_origins)")]
    Origin(String),
}

/// What a connection's handshake is checked against.
#[derive(Clone, Debug)]
pub struct Admission {
    origins: Vec<String>,
    any_origin: bool,
    hosts: Vec<String>,
    bound: SocketAddr,
}

/// An origin as compared: lower case, no trailing `/`.
fn normal(origin: &str) -> String {
    origin.trim().trim_end_matches('/').to_ascii_lowercase()
}

impl Admission {
    /// The rules of `settings` for a server bound to `bound`.
    pub fn new(settings: &LiveSection, bound: SocketAddr) -> Self {
        let mut origins: Vec<String> = FOXGLOVE_ORIGINS.iter().map(|o| normal(o)).collect();
        origins.extend(settings.allowed_origins.iter().map(|o| normal(o)));
        Self {
            any_origin: settings.allowed_origins.iter().any(|o| o.trim() == "*"),
            origins,
            hosts: settings
                .allowed_hosts
                .iter()
                .map(|h| h.trim().to_ascii_lowercase())
                .collect(),
            bound,
        }
    }

    /// Whether a handshake with these headers may complete: `Err` says why
    /// not.
    pub fn check(&self, origin: Option<&str>, host: Option<&str>) -> Result<(), HandshakeRefusal> {
        if let Some(host) = host.filter(|h| !self.host_allowed(h)) {
            return Err(HandshakeRefusal::Host(host.into()));
        }
        match origin {
            None => Ok(()),
            Some(_) if self.any_origin => Ok(()),
            Some(origin) if self.origins.contains(&normal(origin)) => Ok(()),
            Some(origin) => Err(HandshakeRefusal::Origin(origin.into())),
        }
    }

    fn host_allowed(&self, host: &str) -> bool {
        let host = host.trim().to_ascii_lowercase();
        // Strip the port: `[::1]:8765`, `127.0.0.1:8765`, `localhost:8765`.
        let name = if let Some(rest) = host.strip_prefix('[') {
            rest.split(']').next().unwrap_or_default()
        } else {
            match host.rsplit_once(':') {
                Some((name, port)) if port.bytes().all(|b| b.is_ascii_digit()) => name,
                _ => host.as_str(),
            }
        };
        if name == "localhost" || self.hosts.iter().any(|h| h == name || *h == host) {
            return true;
        }
        match name.parse::<IpAddr>() {
            Ok(ip) => {
                let bound = self.bound.ip();
                bound.is_unspecified() || ip == bound || (ip.is_loopback() && bound.is_loopback())
            }
            Err(_) => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn admission(origins: &[&str], hosts: &[&str], bound: &str) -> Admission {
        let settings = LiveSection {
            allowed_origins: origins.iter().map(|s| s.to_string()).collect(),
            allowed_hosts: hosts.iter().map(|s| s.to_string()).collect(),
            ..LiveSection::default()
        };
        Admission::new(&settings, bound.parse().unwrap())
    }

    #[test]
    fn native_clients_and_foxglove_are_served_other_pages_refused() {
        let a = admission(&[], &[], "127.0.0.1:8765");
        assert_eq!(a.check(None, Some("127.0.0.1:8765")), Ok(()));
        assert_eq!(a.check(None, None), Ok(()));
        assert_eq!(
            a.check(Some("https://app.foxglove.dev"), Some("127.0.0.1:8765")),
            Ok(())
        );
        assert_eq!(
            a.check(Some("https://APP.foxglove.dev/"), Some("localhost:8765")),
            Ok(())
        );
        assert_eq!(a.check(Some("file://"), Some("127.0.0.1:8765")), Ok(()));
        let e = a
            .check(Some("https://evil.example.com"), Some("127.0.0.1:8765"))
            .unwrap_err();
        assert_eq!(
            e,
            HandshakeRefusal::Origin("https://evil.example.com".into())
        );
        assert!(
            e.to_string()
                .contains("\"https://evil.example.com\" may not connect"),
            "{e}"
        );
        // A look-alike is no match, nor is the literal "null" of a
        // sandboxed frame.
        for origin in [
            "https://app.foxglove.dev.evil.com",
            "null",
            "http://app.foxglove.dev",
        ] {
            assert!(a.check(Some(origin), None).is_err(), "{origin}");
        }
    }

    #[test]
    fn listed_origins_are_served_and_a_star_serves_any() {
        let a = admission(&["http://127.0.0.1:3000"], &[], "127.0.0.1:8765");
        assert_eq!(a.check(Some("http://127.0.0.1:3000"), None), Ok(()));
        assert!(a.check(Some("http://localhost:3000"), None).is_err());
        let any = admission(&["*"], &[], "127.0.0.1:8765");
        assert_eq!(any.check(Some("https://anything.example"), None), Ok(()));
    }

    #[test]
    fn a_host_that_is_a_name_is_refused_unless_listed() {
        let a = admission(&[], &["exo-pc.local"], "127.0.0.1:8765");
        for ok in [
            "127.0.0.1:8765",
            "localhost",
            "LOCALHOST:8765",
            "[::1]:8765",
            "exo-pc.local:8765",
        ] {
            assert_eq!(a.check(None, Some(ok)), Ok(()), "{ok}");
        }
        for bad in [
            "attacker.example",
            "attacker.example:8765",
            "10.0.0.5:8765",
            "localhost.evil.com",
        ] {
            let e = a.check(None, Some(bad)).unwrap_err();
            assert_eq!(e, HandshakeRefusal::Host(bad.into()));
            assert!(
                e.to_string().contains("is not this server's address"),
                "{bad}: {e}"
            );
        }
        // Bound to every address: any address of this machine is fine, a
        // name still is not.
        let all = admission(&[], &[], "0.0.0.0:8765");
        assert_eq!(all.check(None, Some("192.168.1.20:8765")), Ok(()));
        assert!(all.check(None, Some("attacker.example:8765")).is_err());
        // Bound to one LAN address: that one.
        let lan = admission(&[], &[], "192.168.1.20:8765");
        assert_eq!(lan.check(None, Some("192.168.1.20:8765")), Ok(()));
        assert!(lan.check(None, Some("192.168.1.21:8765")).is_err());
    }
}
