//! Who may talk to the server: the `Host` it was reached by, the `Origin` of
//! a browser's request, the body's media type and the access token, checked
//! on every request (the WebSocket upgrade included) before any handler
//! runs; plus the security headers of every response.
//!
//! - A `Host` other than the bound address (or, on loopback, `localhost`,
//!   `127.0.0.1` and `[::1]` with the bound port), or a host the operator
//!   allowed, is refused with 421: a DNS-rebinding page never gets an answer.
//! - A browser request (`Origin` present, or `Sec-Fetch-Site: cross-site`)
//!   from another origin than the server's own is refused with 403: a page
//!   the operator visits cannot drive, read or poison a calibration.
//! - A `POST` whose body is not `application/json` is refused with 415, so
//!   no cross-site "simple request" (a form, `text/plain`) reaches a handler.
//! - With a token, every `/v1` request must present it (compared in constant
//!   time); the static UI files need none.
//!
//! Every error response leaves as the documented JSON body (`ErrorReply`),
//! also those written by the framework before a handler runs (a path segment
//! that does not parse, a body over the limit, a WebSocket route asked without
//! the upgrade headers, a missing query parameter).

use std::net::SocketAddr;
use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::Response;

use crate::api_error::ApiError;

/// The guard's settings, fixed once the address is bound.
#[derive(Debug, Clone)]
pub(crate) struct Guard {
    /// Accepted `Host` values, lower case (`host` and `host:port`).
    hosts: Vec<String>,
    token: Option<String>,
}

/// Compares two byte strings in time that depends only on the longer one's
/// length, not on where they differ or whether their lengths do.
pub(crate) fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let n = a.len().max(b.len());
    let mut diff = u8::from(a.len() != b.len());
    for i in 0..n {
        diff |= a.get(i).copied().unwrap_or(0) ^ b.get(i).copied().unwrap_or(0);
    }
    diff == 0
}

/// The token a request presents: `Authorization: Bearer T` (the scheme's
/// name in any case, RFC 9110 section 11.1), or `?token=T` (for WebSocket
/// clients and the web page, which cannot set headers).
fn presented_token(req: &Request) -> Option<&str> {
    if let Some(v) = req.headers().get(header::AUTHORIZATION)
        && let Ok(v) = v.to_str()
        && let Some((scheme, t)) = v.trim_start().split_once(' ')
        && scheme.eq_ignore_ascii_case("bearer")
    {
        return Some(t.trim());
    }
    req.uri()
        .query()?
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="))
}

impl Guard {
    /// The guard of a server bound at `addr` that also answers to `allowed`.
    pub(crate) fn new(addr: SocketAddr, allowed: &[String], token: Option<String>) -> Self {
        let port = addr.port();
        let mut hosts = vec![addr.to_string()];
        if addr.ip().is_loopback() {
            for h in ["localhost", "127.0.0.1", "[::1]"] {
                hosts.push(format!("{h}:{port}"));
            }
        }
        for h in allowed {
            let h = h.to_ascii_lowercase();
            // A bare name is allowed with the bound port and without one (a
            // proxy on the default port).
            if !h.contains(':') || h.ends_with(']') {
                hosts.push(format!("{h}:{port}"));
            }
            hosts.push(h);
        }
        Self { hosts, token }
    }

    fn host_allowed(&self, headers: &HeaderMap, req: &Request) -> bool {
        let host = headers
            .get(header::HOST)
            .and_then(|h| h.to_str().ok())
            .or_else(|| req.uri().authority().map(|a| a.as_str()));
        host.is_some_and(|h| self.hosts.iter().any(|a| a.eq_ignore_ascii_case(h.trim())))
    }

    fn origin_allowed(&self, origin: &str) -> bool {
        let Some(rest) = origin
            .strip_prefix("http://")
            .or_else(|| origin.strip_prefix("https://"))
        else {
            return false;
        };
        self.hosts.iter().any(|h| h.eq_ignore_ascii_case(rest))
    }

    fn refusal(&self, req: &Request) -> Option<ApiError> {
        let headers = req.headers();
        if !self.host_allowed(headers, req) {
            return Some(ApiError::new(
                StatusCode::MISDIRECTED_REQUEST,
                "host_not_allowed",
                "the Host header names neither this server nor a host it was told to answer to (--allow-host)",
            ));
        }
        let origin = headers
            .get(header::ORIGIN)
            .map(|o| o.to_str().unwrap_or(""));
        let cross_site = headers
            .get("sec-fetch-site")
            .is_some_and(|v| v.as_bytes().eq_ignore_ascii_case(b"cross-site"));
        if origin.is_some_and(|o| !self.origin_allowed(o)) || (cross_site && origin.is_none()) {
            return Some(ApiError::new(
                StatusCode::FORBIDDEN,
                "origin_not_allowed",
                "requests from another web origin are refused",
            ));
        }
        if req.method() == Method::POST {
            let json = headers
                .get(header::CONTENT_TYPE)
                .and_then(|v| v.to_str().ok())
                .is_some_and(|v| {
                    v.split(';')
                        .next()
                        .is_some_and(|t| t.trim().eq_ignore_ascii_case("application/json"))
                });
            if !json {
                return Some(ApiError::new(
                    StatusCode::UNSUPPORTED_MEDIA_TYPE,
                    "unsupported_media_type",
                    "request bodies must be sent as Content-Type: application/json",
                ));
            }
        }
        if let Some(token) = &self.token
            && req.uri().path().starts_with("/v1/")
            && !presented_token(req)
                .is_some_and(|t| constant_time_eq(t.as_bytes(), token.as_bytes()))
        {
            return Some(ApiError::new(
                StatusCode::UNAUTHORIZED,
                "unauthorized",
                "missing or wrong access token (Authorization: Bearer TOKEN, or ?token=TOKEN)",
            ));
        }
        None
    }
}

/// The security headers every response carries: no sniffing, no framing,
/// no referrer; the web page itself may load only its own scripts, styles and
/// connections.
fn secure(headers: &mut HeaderMap) {
    let set = |h: &mut HeaderMap, k: &'static str, v: &'static str| {
        h.insert(k, HeaderValue::from_static(v));
    };
    set(headers, "x-content-type-options", "nosniff");
    set(headers, "x-frame-options", "DENY");
    set(headers, "referrer-policy", "no-referrer");
    set(
        headers,
        "content-security-policy",
        "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'",
    );
}

/// The stable code of an error status the framework answered with itself.
fn status_code_name(status: StatusCode) -> &'static str {
    match status {
        StatusCode::NOT_FOUND => "not_found",
        StatusCode::METHOD_NOT_ALLOWED => "method_not_allowed",
        StatusCode::PAYLOAD_TOO_LARGE => "payload_too_large",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::UPGRADE_REQUIRED => "upgrade_required",
        s if s.is_server_error() => "internal",
        _ => "bad_request",
    }
}

/// Most bytes of a framework's plain-text error kept as the message.
const MAX_REJECTION_TEXT: usize = 1024;

/// An error response that is not already JSON, rewritten as [`ApiError`] with
/// the same status and the framework's text as its message.
async fn as_json_error(response: Response) -> Response {
    let status = response.status();
    let is_json = response
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return response;
    }
    let text = axum::body::to_bytes(response.into_body(), 64 * MAX_REJECTION_TEXT)
        .await
        .unwrap_or_default();
    let text = String::from_utf8_lossy(&text);
    let mut message: String = text.trim().chars().take(MAX_REJECTION_TEXT).collect();
    if message.is_empty() {
        message = status.canonical_reason().unwrap_or("error").to_string();
    }
    axum::response::IntoResponse::into_response(ApiError::new(
        status,
        status_code_name(status),
        message,
    ))
}

/// The middleware: refuse, or run the handler; every error as JSON; then add
/// the security headers.
pub(crate) async fn guard(State(g): State<Arc<Guard>>, req: Request, next: Next) -> Response {
    let response = match g.refusal(&req) {
        Some(e) => axum::response::IntoResponse::into_response(e),
        None => next.run(req).await,
    };
    let mut response = as_json_error(response).await;
    secure(response.headers_mut());
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_comparison_ignores_nothing() {
        assert!(constant_time_eq(b"abc", b"abc"));
        assert!(!constant_time_eq(b"abc", b"abd"));
        assert!(!constant_time_eq(b"abc", b"abcd"));
        assert!(!constant_time_eq(b"abcd", b"abc"));
        assert!(!constant_time_eq(b"", b"a"));
        assert!(constant_time_eq(b"", b""));
        // A shorter prefix that zero-pads to the same bytes still differs.
        assert!(!constant_time_eq(b"ab\0", b"ab"));
    }

    #[test]
    fn hosts_and_origins() {
        let g = Guard::new(
            "127.0.0.1:8787".parse().unwrap(),
            &["teleop.lab".into()],
            None,
        );
        for ok in [
            "127.0.0.1:8787",
            "localhost:8787",
            "LOCALHOST:8787",
            "[::1]:8787",
            "teleop.lab",
            "teleop.lab:8787",
        ] {
            assert!(g.hosts.iter().any(|h| h.eq_ignore_ascii_case(ok)), "{ok}");
        }
        for bad in [
            "rebind.attacker.test",
            "localhost:9999",
            "127.0.0.1",
            "evil.teleop.lab",
        ] {
            assert!(
                !g.hosts.iter().any(|h| h.eq_ignore_ascii_case(bad)),
                "{bad}"
            );
        }
        assert!(g.origin_allowed("http://localhost:8787"));
        assert!(g.origin_allowed("https://teleop.lab"));
        for bad in [
            "http://evil.example",
            "null",
            "http://localhost:8787.evil",
            "file://",
            "",
        ] {
            assert!(!g.origin_allowed(bad), "{bad}");
        }
    }
}
