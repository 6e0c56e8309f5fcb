//! The route table (single source of truth for the router and the OpenAPI check) and the
//! middleware: bearer auth, request timeout, metrics, body limit, JSON fallbacks, and the
//! security headers of every response.

use std::time::Instant;

use axum::extract::{DefaultBodyLimit, MatchedPath, Request, State};
use axum::http::{header, HeaderName, HeaderValue};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{delete, get, post, MethodRouter};
use axum::Router;

use super::handlers as h;
use super::metrics::UNMATCHED_ROUTE;
use super::picks as p;
use super::{ApiError, AppState};

/// One route: method, axum path, whether it needs the bearer token, and its handler.
pub struct RouteSpec {
    /// HTTP method, upper case.
    pub method: &'static str,
    /// Path in axum/OpenAPI syntax (`/api/v1/scenes/{id}`).
    pub path: &'static str,
    /// Whether `Authorization: Bearer <token>` is required.
    pub auth: bool,
    /// One-line description (also in the OpenAPI file).
    pub summary: &'static str,
    make: fn() -> MethodRouter<AppState>,
}

/// Every route the server answers. [`app`] builds the router from this table only.
pub const ROUTES: &[RouteSpec] = &[
    RouteSpec {
        method: "GET",
        path: "/",
        auth: false,
        summary: "Dashboard page",
        make: || get(h::index),
    },
    RouteSpec {
        method: "GET",
        path: "/app.js",
        auth: false,
        summary: "Dashboard script",
        make: || get(h::app_js),
    },
    RouteSpec {
        method: "GET",
        path: "/style.css",
        auth: false,
        summary: "Dashboard style",
        make: || get(h::style_css),
    },
    RouteSpec {
        method: "GET",
        path: "/openapi.json",
        auth: false,
        summary: "This API description",
        make: || get(h::openapi),
    },
    RouteSpec {
        method: "GET",
        path: "/metrics",
        auth: false,
        summary: "Prometheus metrics",
        make: || get(h::metrics),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/health",
        auth: false,
        summary: "Liveness",
        make: || get(h::health),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/status",
        auth: false,
        summary: "Camera and store status",
        make: || get(h::status),
    },
    RouteSpec {
        method: "POST",
        path: "/api/v1/capture",
        auth: true,
        summary: "Capture the current frame as a new scene",
        make: || post(h::capture),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/live/rgb.png",
        auth: false,
        summary: "Latest colour frame",
        make: || get(h::live_rgb),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/live/depth.png",
        auth: false,
        summary: "Latest depth frame, colour-mapped",
        make: || get(h::live_depth),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/live/overlay.png",
        auth: false,
        summary: "Live colour frame with the newest posed scene's pose overlay",
        make: || get(super::overlay::live_overlay),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/scenes",
        auth: false,
        summary: "List scenes, newest first",
        make: || get(h::list_scenes),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/scenes/{id}",
        auth: false,
        summary: "One scene",
        make: || get(h::get_scene),
    },
    RouteSpec {
        method: "DELETE",
        path: "/api/v1/scenes/{id}",
        auth: true,
        summary: "Delete a scene",
        make: || delete(h::delete_scene),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/scenes/{id}/rgb.png",
        auth: false,
        summary: "Scene colour image",
        make: || get(h::scene_rgb),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/scenes/{id}/depth.png",
        auth: false,
        summary: "Scene depth, colour-mapped",
        make: || get(h::scene_depth),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/scenes/{id}/overlay.png",
        auth: false,
        summary: "Scene colour image with its pose overlay",
        make: || get(super::overlay::scene_overlay),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/scenes/{id}/bop",
        auth: false,
        summary: "Scene as a BOP tar archive",
        make: || get(h::scene_bop),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/scenes/{id}/poses",
        auth: false,
        summary: "Pose results of a scene",
        make: || get(p::scene_poses),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/scenes/{id}/poses/{index}",
        auth: false,
        summary: "One pose of a scene, also in the robot base frame",
        make: || get(p::scene_pose),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/next-pick",
        auth: false,
        summary: "Next pick of the newest scene in the robot base frame",
        make: || get(p::next_pick),
    },
    RouteSpec {
        method: "POST",
        path: "/api/v1/picks",
        auth: true,
        summary: "Report a pick; the camera acts it out and a new scene is captured",
        make: || post(p::post_pick),
    },
    RouteSpec {
        method: "POST",
        path: "/api/v1/picks/{id}/result",
        auth: true,
        summary: "Report whether a pick's grasp held (success or failure)",
        make: || post(super::feedback::post_result),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/picks",
        auth: false,
        summary: "List picks, newest first",
        make: || get(p::list_picks),
    },
    RouteSpec {
        method: "GET",
        path: "/api/v1/events",
        auth: false,
        summary: "Scene and pick events (server-sent events)",
        make: || get(h::events),
    },
];

/// Compares two byte strings in time independent of where they differ (length leaks).
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let mut diff = u8::from(a.len() != b.len());
    for (i, x) in a.iter().enumerate() {
        let y = b.get(i).copied().unwrap_or(0);
        diff |= x ^ y;
    }
    std::hint::black_box(diff) == 0
}

/// The credentials of an `Authorization: Bearer <token>` value. The scheme is
/// case-insensitive (RFC 7235 §2.1: `bearer`, `BEARER` are `Bearer`), separated from the
/// token by one or more spaces.
pub fn bearer_token(value: &str) -> Option<&str> {
    let (scheme, rest) = value.trim_start().split_once(' ')?;
    if !scheme.eq_ignore_ascii_case("bearer") {
        return None;
    }
    Some(rest.trim())
}

async fn require_token(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let expected = state.inner.settings.auth_token.as_bytes();
    let given = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(bearer_token);
    match given {
        Some(t) if constant_time_eq(t.as_bytes(), expected) => next.run(req).await,
        _ => ApiError::Unauthorized.into_response(),
    }
}

async fn track(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let started = Instant::now();
    let method = req.method().as_str().to_string();
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| UNMATCHED_ROUTE.to_string(), |p| p.as_str().to_string());
    let timeout = state.inner.settings.request_timeout;
    let resp = match tokio::time::timeout(timeout, next.run(req)).await {
        Ok(r) => r,
        Err(_) => ApiError::Timeout.into_response(),
    };
    state.inner.metrics.record(&method, &route, resp.status().as_u16(), started.elapsed());
    resp
}

/// `Content-Security-Policy` of every response: the dashboard loads its script, style and
/// images from this origin only (live images as `blob:` URLs), talks to this origin only, and
/// may not be framed (it keeps the token in `localStorage` and has delete buttons).
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'none'; script-src 'self'; \
style-src 'self'; img-src 'self' blob: data:; connect-src 'self'; base-uri 'none'; \
form-action 'none'; frame-ancestors 'none'";

/// Headers every response carries (issue #16 item 11): no framing (clickjacking), no MIME
/// sniffing, no referrer, the CSP above.
pub const SECURITY_HEADERS: [(&str, &str); 4] = [
    ("x-frame-options", "DENY"),
    ("content-security-policy", CONTENT_SECURITY_POLICY),
    ("x-content-type-options", "nosniff"),
    ("referrer-policy", "no-referrer"),
];

async fn security_headers(mut resp: Response) -> Response {
    let h = resp.headers_mut();
    for (name, value) in SECURITY_HEADERS {
        h.insert(HeaderName::from_static(name), HeaderValue::from_static(value));
    }
    resp
}

async fn not_found() -> ApiError {
    ApiError::RouteNotFound
}

async fn method_not_allowed() -> ApiError {
    ApiError::MethodNotAllowed
}

/// The whole HTTP application over `state`.
pub fn app(state: AppState) -> Router {
    let mut router: Router<AppState> = Router::new();
    for r in ROUTES {
        let mut m = (r.make)();
        if r.auth {
            m = m.route_layer(middleware::from_fn_with_state(state.clone(), require_token));
        }
        router = router.route(r.path, m);
    }
    let limit = state.inner.settings.body_limit_bytes;
    router
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(limit))
        .layer(middleware::from_fn_with_state(state.clone(), track))
        .layer(middleware::map_response(security_headers))
        .with_state(state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_time_eq_is_equality() {
        assert!(constant_time_eq(b"abc", b"abc"));
        assert!(!constant_time_eq(b"abc", b"abd"));
        assert!(!constant_time_eq(b"abc", b"abcd"));
        assert!(!constant_time_eq(b"abcd", b"abc"));
        assert!(!constant_time_eq(b"", b"a"));
        assert!(constant_time_eq(b"", b""));
    }

    /// Issue #16 item 11: the scheme is case-insensitive, the token is what follows it.
    #[test]
    fn bearer_scheme_is_case_insensitive() {
        for v in ["Bearer abc", "bearer abc", "BEARER  abc ", " bEaReR abc"] {
            assert_eq!(bearer_token(v), Some("abc"), "{v:?}");
        }
        for v in ["Basic abc", "Bearerabc", "Bearer", "abc"] {
            assert_eq!(bearer_token(v).filter(|t| !t.is_empty()), None, "{v:?}");
        }
    }

    #[test]
    fn table_has_no_duplicates() {
        let mut seen = std::collections::BTreeSet::new();
        for r in ROUTES {
            assert!(seen.insert((r.method, r.path)), "{} {}", r.method, r.path);
        }
    }
}
