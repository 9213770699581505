//! Origins and hosts: no web page of another site may drive the robot.
//!
//! A browser sends cross-site requests on behalf of any page the operator
//! visits, and a page can reach a server on the operator's loopback
//! interface through a name of its own that resolves to 127.0.0.1 (DNS
//! rebinding). Two checks close both, before the token is looked at:
//!
//! - **Host**, on every address the server listens on: a request whose
//!   `Host` is not `localhost`, `127.0.0.1` or `[::1]`, nor a name given
//!   with `--allow-host`, nor the address the server listens on (any port;
//!   listening on every address, `0.0.0.0` or `::`, any IP address), is
//!   refused with 403 `forbidden_host`. A rebinding page's requests carry
//!   its own name as `Host`, never an IP address: a server on the LAN
//!   reached by a name (`robot.lab`) must be told it with `--allow-host`.
//! - **Origin**: a WebSocket upgrade, or any request that is not `GET`,
//!   `HEAD` or `OPTIONS`, whose `Origin` names another origin than the
//!   server's own (the `Host` it was reached by) or one given with
//!   `--allow-origin`, is refused with 403 `forbidden_origin`. Requests with
//!   no `Origin` (curl, orchestrators, tests) are not browsers' and pass.
//!
//! Listening on a non-loopback address without a token is refused at start
//! (`main`), unless `--no-auth`.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr};

use axum::http::{header, HeaderMap, Method};

use super::error::ApiError;

/// Who may reach the server: built once at start from the listen address
/// and the `--allow-origin` / `--allow-host` flags.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Guard {
    /// The address the server listens on (`None`: loopback alone), whose
    /// `Host` it answers beside the loopback names.
    pub listen: Option<IpAddr>,
    /// Further host names accepted in `Host` (lower case, no port).
    pub allowed_hosts: Vec<String>,
    /// Further origins accepted in `Origin` (`scheme://host[:port]`, lower
    /// case).
    pub allowed_origins: Vec<String>,
}

/// A flag's value that is not a host name or an origin.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{flag} {value}: {why}")]
pub struct GuardError {
    /// `--allow-host` or `--allow-origin`.
    pub flag: &'static str,
    /// The value given.
    pub value: String,
    /// What is wrong with it.
    pub why: &'static str,
}

impl Guard {
    /// The guard of a server listening on `listen`, with the extra names
    /// and origins of the command line, each checked.
    pub fn new(listen: IpAddr, hosts: &[String], origins: &[String]) -> Result<Self, GuardError> {
        let allowed_hosts = hosts
            .iter()
            .map(|h| {
                let bad = |why| GuardError {
                    flag: "--allow-host",
                    value: h.clone(),
                    why,
                };
                let name = h.trim().to_ascii_lowercase();
                if name.is_empty() {
                    return Err(bad("empty host name"));
                }
                if name.contains("://") || name.contains('/') {
                    return Err(bad("a host name, without scheme or path (e.g. robot.lab)"));
                }
                if host_of(&name) != name {
                    return Err(bad("a host name without a port (any port is accepted)"));
                }
                Ok(name)
            })
            .collect::<Result<_, _>>()?;
        let allowed_origins = origins
            .iter()
            .map(|o| {
                normalize_origin(o).ok_or_else(|| GuardError {
                    flag: "--allow-origin",
                    value: o.clone(),
                    why: "an origin is scheme://host[:port], e.g. http://robot.lab:8080",
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            listen: (!listen.is_loopback()).then_some(listen),
            allowed_hosts,
            allowed_origins,
        })
    }

    /// Whether a request with these headers and method may go on; the
    /// refusal otherwise.
    pub fn check(&self, method: &Method, headers: &HeaderMap) -> Result<(), ApiError> {
        let host = headers.get(header::HOST).and_then(|h| h.to_str().ok());
        if let Some(host) = host {
            if !self.host_allowed(host) {
                let listen = match self.listen {
                    None => String::new(),
                    Some(ip) if ip.is_unspecified() => ", any IP address".into(),
                    Some(IpAddr::V6(ip)) => format!(", [{ip}]"),
                    Some(ip) => format!(", {ip}"),
                };
                let told: String = self
                    .allowed_hosts
                    .iter()
                    .map(|h| format!(", {h}"))
                    .collect();
                return Err(ApiError::forbidden(
                    "forbidden_host",
                    format!(
                        "Host `{}` is not this server's: it answers localhost, 127.0.0.1, \
                         [::1]{listen}{told} (start it with --allow-host NAME to accept \
                         another name)",
                        crate::ops::audit::cut(host, 100)
                    ),
                ));
            }
        }
        let upgrade = headers
            .get(header::UPGRADE)
            .and_then(|u| u.to_str().ok())
            .is_some_and(|u| u.eq_ignore_ascii_case("websocket"));
        let reads = matches!(*method, Method::GET | Method::HEAD | Method::OPTIONS);
        if reads && !upgrade {
            return Ok(());
        }
        let Some(origin) = headers.get(header::ORIGIN) else {
            return Ok(());
        };
        let given = origin.to_str().unwrap_or("");
        let own = |o: &str| {
            host.is_some_and(|h| {
                let h = h.to_ascii_lowercase();
                o == format!("http://{h}") || o == format!("https://{h}")
            })
        };
        match normalize_origin(given) {
            Some(o) if own(&o) || self.allowed_origins.contains(&o) => Ok(()),
            _ => Err(ApiError::forbidden(
                "forbidden_origin",
                format!(
                    "Origin `{given}` is not this server's: a page of another site may not \
                     drive the robot (start the server with --allow-origin ORIGIN to trust it)"
                ),
            )),
        }
    }
}

impl Guard {
    /// Whether a request's `Host` names this server: a loopback name, a
    /// name given with `--allow-host`, or the address it listens on (any
    /// IP address where it listens on every one); any port.
    pub fn host_allowed(&self, host: &str) -> bool {
        // No allocation for the loopback names every local client sends.
        let name = host_of(host);
        let local = ["localhost", "127.0.0.1", "[::1]"]
            .iter()
            .any(|l| name.eq_ignore_ascii_case(l));
        if local
            || self
                .allowed_hosts
                .iter()
                .any(|a| name.eq_ignore_ascii_case(a))
        {
            return true;
        }
        let Some(listen) = self.listen else {
            return false;
        };
        let ip = match name.strip_prefix('[').and_then(|n| n.strip_suffix(']')) {
            Some(v6) => v6.parse::<Ipv6Addr>().ok().map(IpAddr::V6),
            None => name.parse::<Ipv4Addr>().ok().map(IpAddr::V4),
        };
        ip.is_some_and(|ip| listen.is_unspecified() || ip == listen)
    }
}

/// The host part of a `Host` value: without the port, brackets kept for
/// IPv6 (`[::1]:8080` → `[::1]`).
fn host_of(host: &str) -> &str {
    if let Some(end) = host.strip_prefix('[').and_then(|r| r.find(']')) {
        return &host[..end + 2];
    }
    match host.rsplit_once(':') {
        Some((name, port)) if port.chars().all(|c| c.is_ascii_digit()) => name,
        _ => host,
    }
}

/// `scheme://host[:port]` in lower case without a trailing slash, or `None`
/// for anything else (`null`, a path, no scheme).
fn normalize_origin(origin: &str) -> Option<String> {
    let o = origin.trim().trim_end_matches('/').to_ascii_lowercase();
    let (scheme, authority) = o.split_once("://")?;
    let scheme_ok = !scheme.is_empty()
        && scheme
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c));
    let authority_ok = !authority.is_empty()
        && !authority.contains(['/', '?', '#', '@', ' '])
        && !host_of(authority).is_empty();
    (scheme_ok && authority_ok).then_some(o)
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    const LOOPBACK: IpAddr = IpAddr::V4(Ipv4Addr::LOCALHOST);

    fn headers(pairs: &[(header::HeaderName, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(k.clone(), HeaderValue::from_str(v).unwrap());
        }
        h
    }

    fn code(r: Result<(), ApiError>) -> &'static str {
        r.err().map_or("ok", |e| e.code)
    }

    #[test]
    fn host_part_of_a_host_header() {
        assert_eq!(host_of("localhost:8080"), "localhost");
        assert_eq!(host_of("127.0.0.1"), "127.0.0.1");
        assert_eq!(host_of("[::1]:9"), "[::1]");
        assert_eq!(host_of("[::1]"), "[::1]");
        assert_eq!(host_of("robot.lab"), "robot.lab");
    }

    #[test]
    fn origins_are_normalized_or_refused() {
        assert_eq!(
            normalize_origin("HTTP://Robot.Lab:8080/").as_deref(),
            Some("http://robot.lab:8080")
        );
        for bad in [
            "null",
            "",
            "robot.lab",
            "http://",
            "http://a/b",
            "http://u@a",
        ] {
            assert_eq!(normalize_origin(bad), None, "{bad}");
        }
    }

    #[test]
    fn loopback_server_refuses_foreign_hosts_on_every_method() {
        let g = Guard::new(LOOPBACK, &[], &[]).unwrap();
        for host in ["localhost:8080", "127.0.0.1:1", "[::1]:8080", "LOCALHOST"] {
            let h = headers(&[(header::HOST, host)]);
            assert_eq!(code(g.check(&Method::GET, &h)), "ok", "{host}");
        }
        for host in [
            "evil.example:8080",
            "127.0.0.1.evil.example",
            "localhost.evil",
        ] {
            let h = headers(&[(header::HOST, host)]);
            assert_eq!(code(g.check(&Method::GET, &h)), "forbidden_host", "{host}");
            assert_eq!(code(g.check(&Method::POST, &h)), "forbidden_host");
        }
        let g = Guard::new(LOOPBACK, &["Robot.Lab".into()], &[]).unwrap();
        let h = headers(&[(header::HOST, "robot.lab:8080")]);
        assert_eq!(code(g.check(&Method::GET, &h)), "ok");
    }

    #[test]
    fn off_loopback_the_host_is_the_listen_address_or_a_name_given() {
        let check =
            |g: &Guard, host: &str| code(g.check(&Method::GET, &headers(&[(header::HOST, host)])));
        let lan = Guard::new("192.0.2.2".parse().unwrap(), &["robot.lab".into()], &[]).unwrap();
        for ok in [
            "192.0.2.2:8080",
            "192.0.2.2",
            "robot.lab:8080",
            "localhost:8080",
            "127.0.0.1",
        ] {
            assert_eq!(check(&lan, ok), "ok", "{ok}");
        }
        // A rebinding page's own name, another address of the LAN, a name
        // that merely starts like the address.
        for bad in [
            "evil.example:8080",
            "192.0.2.3:8080",
            "192.0.2.2.evil.example",
        ] {
            assert_eq!(check(&lan, bad), "forbidden_host", "{bad}");
        }
        let e = lan
            .check(&Method::GET, &headers(&[(header::HOST, "evil.example")]))
            .unwrap_err();
        assert!(e.message.contains("192.0.2.2, robot.lab"), "{}", e.message);
        // On every address: any IP address, no name it was not told.
        let any = Guard::new("0.0.0.0".parse().unwrap(), &[], &[]).unwrap();
        for ok in ["192.0.2.2:8080", "10.1.2.3", "[fe80::1]:8080", "localhost"] {
            assert_eq!(check(&any, ok), "ok", "{ok}");
        }
        for bad in ["evil.example", "10.1.2.3.nip.io", "robot.lab"] {
            assert_eq!(check(&any, bad), "forbidden_host", "{bad}");
        }
        let v6 = Guard::new("::".parse().unwrap(), &[], &[]).unwrap();
        assert_eq!(check(&v6, "[2001:db8::1]:80"), "ok");
        assert_eq!(check(&v6, "rebind.example"), "forbidden_host");
    }

    #[test]
    fn foreign_origins_may_read_but_not_change_or_upgrade() {
        let g = Guard::new(LOOPBACK, &[], &["http://app.example:3000".into()]).unwrap();
        let at =
            |origin: &str| headers(&[(header::HOST, "127.0.0.1:8080"), (header::ORIGIN, origin)]);
        let foreign = at("http://evil.example");
        assert_eq!(code(g.check(&Method::GET, &foreign)), "ok");
        assert_eq!(code(g.check(&Method::HEAD, &foreign)), "ok");
        for m in [Method::POST, Method::PATCH, Method::DELETE, Method::PUT] {
            assert_eq!(code(g.check(&m, &foreign)), "forbidden_origin", "{m}");
        }
        let mut upgrade = foreign.clone();
        upgrade.insert(header::UPGRADE, HeaderValue::from_static("websocket"));
        assert_eq!(code(g.check(&Method::GET, &upgrade)), "forbidden_origin");
        for o in ["null", "http://127.0.0.1:8081", "https://127.0.0.1:80808"] {
            assert_eq!(
                code(g.check(&Method::POST, &at(o))),
                "forbidden_origin",
                "{o}"
            );
        }
        // The server's own origin, the allowed one, and none at all pass.
        for o in [
            "http://127.0.0.1:8080",
            "https://127.0.0.1:8080",
            "http://app.example:3000",
        ] {
            assert_eq!(code(g.check(&Method::POST, &at(o))), "ok", "{o}");
        }
        let none = headers(&[(header::HOST, "127.0.0.1:8080")]);
        assert_eq!(code(g.check(&Method::POST, &none)), "ok");
    }

    #[test]
    fn bad_flags_are_refused_naming_the_flag() {
        let e = Guard::new(LOOPBACK, &["http://robot.lab".into()], &[]).unwrap_err();
        assert_eq!(e.flag, "--allow-host");
        let e = Guard::new(LOOPBACK, &["robot.lab:80".into()], &[]).unwrap_err();
        assert_eq!(e.flag, "--allow-host");
        let e = Guard::new(LOOPBACK, &[], &["robot.lab".into()]).unwrap_err();
        assert_eq!(e.flag, "--allow-origin");
        assert!(e.to_string().starts_with("--allow-origin robot.lab: "));
    }
}
