//! The server's door policy: which `Host` names it answers for, how its session cookie
//! is set, and how often a principal may ask and a sign-in may be tried.

use std::num::NonZeroU32;
use std::time::Duration;

use axum::http::HeaderValue;
use governor::clock::{Clock, DefaultClock};
use governor::{DefaultKeyedRateLimiter, Quota, RateLimiter};

use crate::config::AuthMode;

/// The session cookie's name.
pub const SESSION_COOKIE: &str = "csdlab_session";
/// Login attempts per minute, per address and per user name.
const LOGIN_ATTEMPTS_PER_MINUTE: u32 = 10;

/// The access settings of a running server.
pub struct Gate {
    pub mode: AuthMode,
    /// Accepted `Host` names besides the loopback ones, lower case, with any port.
    public_host: Option<String>,
    /// `https` behind TLS (cookies are then Secure), else `http`.
    scheme: &'static str,
    requests: DefaultKeyedRateLimiter<String>,
    login_by_address: DefaultKeyedRateLimiter<String>,
    login_by_user: DefaultKeyedRateLimiter<String>,
}

fn limiter(per_period: u32, period: Duration, burst: u32) -> DefaultKeyedRateLimiter<String> {
    let burst = NonZeroU32::new(burst.max(1)).expect("at least 1");
    let quota = Quota::with_period(period / per_period.max(1))
        .expect("a period above zero")
        .allow_burst(burst);
    RateLimiter::keyed(quota)
}

/// The host of a URL like `https://csdlab.example.com:8443/path`, without its port.
fn url_host(url: &str) -> Option<(&'static str, String)> {
    let (scheme, rest) = if let Some(rest) = url.strip_prefix("https://") {
        ("https", rest)
    } else {
        ("http", url.strip_prefix("http://")?)
    };
    let authority = rest.split('/').next()?;
    Some((scheme, host_name(authority).to_ascii_lowercase()))
}

/// `host:port` or `[v6]:port` without the port.
fn host_name(authority: &str) -> &str {
    if authority.starts_with('[') {
        authority
            .split(']')
            .next()
            .map_or(authority, |h| &authority[..h.len() + 1])
    } else {
        authority
            .rsplit_once(':')
            .map_or(authority, |(host, _)| host)
    }
}

impl Gate {
    pub fn new(mode: AuthMode, public_url: Option<&str>, requests_per_s: u32) -> Gate {
        let (scheme, public_host) = match public_url.and_then(url_host) {
            Some((scheme, host)) => (scheme, Some(host)),
            None => ("http", None),
        };
        Gate {
            mode,
            public_host,
            scheme,
            requests: limiter(requests_per_s, Duration::from_secs(1), requests_per_s * 4),
            login_by_address: limiter(
                LOGIN_ATTEMPTS_PER_MINUTE,
                Duration::from_secs(60),
                LOGIN_ATTEMPTS_PER_MINUTE,
            ),
            login_by_user: limiter(
                LOGIN_ATTEMPTS_PER_MINUTE,
                Duration::from_secs(60),
                LOGIN_ATTEMPTS_PER_MINUTE,
            ),
        }
    }

    /// Ok, or how long `user` must wait before their next request.
    pub fn request(&self, user: &str) -> Result<(), Duration> {
        let now = DefaultClock::default().now();
        self.requests
            .check_key(&user.to_ascii_lowercase())
            .map_err(|not_until| not_until.wait_time_from(now))
    }

    /// This server's origin when reached by `host`.
    pub fn origin(&self, host: &str) -> String {
        format!("{}://{}", self.scheme, host)
    }

    pub fn host_allowed(&self, host: &str) -> bool {
        let name = host_name(host).to_ascii_lowercase();
        matches!(name.as_str(), "localhost" | "127.0.0.1" | "[::1]")
            || self.public_host.as_deref() == Some(name.as_str())
    }

    /// The `Set-Cookie` value that opens a session.
    pub fn session_cookie(&self, secret: &str) -> HeaderValue {
        let secure = if self.scheme == "https" {
            "; Secure"
        } else {
            ""
        };
        HeaderValue::from_str(&format!(
            "{SESSION_COOKIE}={secret}; HttpOnly; SameSite=Strict; Path=/{secure}"
        ))
        .expect("a base64url secret is a header value")
    }

    /// The `Set-Cookie` value that ends one.
    pub fn cleared_cookie(&self) -> HeaderValue {
        HeaderValue::from_static("csdlab_session=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0")
    }

    /// Ok, or how long to wait before the next login attempt from `address` as `user`.
    pub fn login_attempt(&self, address: &str, user: &str) -> Result<(), Duration> {
        let now = DefaultClock::default().now();
        let by_address = self.login_by_address.check_key(&address.to_string());
        let by_user = self.login_by_user.check_key(&user.to_ascii_lowercase());
        match (by_address, by_user) {
            (Ok(()), Ok(())) => Ok(()),
            (Err(not_until), _) | (_, Err(not_until)) => Err(not_until.wait_time_from(now)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_names_and_the_public_host_are_served_any_other_is_not() {
        let gate = Gate::new(
            AuthMode::Session,
            Some("https://CSD.example.com/csdlab"),
            10,
        );
        for host in [
            "localhost",
            "127.0.0.1:8080",
            "[::1]:9",
            "csd.example.com",
            "csd.example.com:443",
        ] {
            assert!(gate.host_allowed(host), "{host}");
        }
        for host in [
            "evil.example",
            "csd.example.com.evil.example",
            "127.0.0.2",
            "[::2]:80",
        ] {
            assert!(!gate.host_allowed(host), "{host}");
        }
        assert!(
            gate.session_cookie("s")
                .to_str()
                .unwrap()
                .ends_with("; Secure")
        );
        assert_eq!(gate.origin("csd.example.com"), "https://csd.example.com");
    }

    #[test]
    fn the_eleventh_sign_in_in_a_minute_waits() {
        let gate = Gate::new(AuthMode::Session, None, 10);
        for _ in 0..LOGIN_ATTEMPTS_PER_MINUTE {
            assert!(gate.login_attempt("10.0.0.1", "alice").is_ok());
        }
        let wait = gate.login_attempt("10.0.0.1", "bob").unwrap_err();
        assert!(wait > Duration::ZERO && wait <= Duration::from_secs(60));
        assert!(
            gate.login_attempt("10.0.0.2", "alice").is_err(),
            "per user too"
        );
        assert!(
            !gate
                .session_cookie("s")
                .to_str()
                .unwrap()
                .contains("Secure")
        );
    }
}
