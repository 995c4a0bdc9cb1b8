//! Who may use the service: a bearer token (header, or `?token=` where a browser
//! cannot set headers: WebSockets, the dashboard page), and the Origin a WebSocket
//! upgrade comes from (any web page the user opens could otherwise read the stream).

use super::AppState;
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::sync::Arc;

/// The access rules of one running service.
#[derive(Debug, Clone, Default)]
pub struct Access {
    /// Required on every route but `/health` when set.
    pub token: Option<String>,
    /// Origins allowed besides the server's own host (`http://host:port`).
    pub allowed_origins: Vec<String>,
}

/// Equal in time independent of where they differ (a token must not leak by timing).
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The token a request carries: `Authorization: Bearer …`, else `?token=…`.
pub fn request_token(headers: &HeaderMap, query: Option<&str>) -> Option<String> {
    if let Some(v) = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
    {
        return Some(v.trim().to_string());
    }
    let pairs: Vec<(String, String)> = serde_urlencoded::from_str(query?).ok()?;
    pairs
        .into_iter()
        .find(|(k, _)| k == "token")
        .map(|(_, v)| v)
}

impl Access {
    pub fn allows_token(&self, headers: &HeaderMap, query: Option<&str>) -> bool {
        match &self.token {
            None => true,
            Some(t) => {
                request_token(headers, query).is_some_and(|got| same(got.as_bytes(), t.as_bytes()))
            }
        }
    }

    /// A request without an Origin (not a browser) passes; a browser's must be the
    /// server's own host or one allowed.
    pub fn allows_origin(&self, headers: &HeaderMap) -> bool {
        let Some(origin) = headers.get(header::ORIGIN).and_then(|v| v.to_str().ok()) else {
            return true;
        };
        let host = headers.get(header::HOST).and_then(|v| v.to_str().ok());
        let own = host
            .is_some_and(|h| origin == format!("http://{h}") || origin == format!("https://{h}"));
        own || self.allowed_origins.iter().any(|o| o == origin)
    }
}

/// Middleware: 401 without the token on every route but `/health`.
pub async fn require_token(State(s): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    if req.uri().path() == "/health" || s.access.allows_token(req.headers(), req.uri().query()) {
        return next.run(req).await;
    }
    (
        StatusCode::UNAUTHORIZED,
        [(header::WWW_AUTHENTICATE, "Bearer")],
        axum::Json(serde_json::json!({
            "error": "this service needs its token: Authorization: Bearer <token>, or ?token=<token>"
        })),
    )
        .into_response()
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    #[test]
    fn tokens_from_the_header_or_the_query_and_origins_from_the_host() {
        let a = Access {
            token: Some("s3cret".into()),
            allowed_origins: vec!["http://lab-dashboard:3000".into()],
        };
        let mut h = HeaderMap::new();
        assert!(!a.allows_token(&h, None));
        assert!(a.allows_token(&h, Some("hz=50&token=s3cret")));
        assert!(!a.allows_token(&h, Some("token=s3cre")));
        h.insert(
            header::AUTHORIZATION,
            HeaderValue::from_static("Bearer s3cret"),
        );
        assert!(a.allows_token(&h, None));
        let mut h = HeaderMap::new();
        h.insert(header::HOST, HeaderValue::from_static("127.0.0.1:8080"));
        assert!(a.allows_origin(&h));
        h.insert(
            header::ORIGIN,
            HeaderValue::from_static("http://127.0.0.1:8080"),
        );
        assert!(a.allows_origin(&h));
        h.insert(
            header::ORIGIN,
            HeaderValue::from_static("http://evil.example"),
        );
        assert!(!a.allows_origin(&h));
        h.insert(
            header::ORIGIN,
            HeaderValue::from_static("http://lab-dashboard:3000"),
        );
        assert!(a.allows_origin(&h));
        assert!(Access::default().allows_token(&HeaderMap::new(), None));
    }
}
