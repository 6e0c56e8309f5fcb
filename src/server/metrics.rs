//! Prometheus text exposition (format 0.0.4) written by hand: request counts and latency
//! histograms per route, plus camera and store gauges.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

use super::live::LiveStatus;

/// Upper bounds of the request-latency histogram buckets, seconds.
pub const LATENCY_BUCKETS_S: [f64; 10] =
    [0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 1.0, 5.0];

/// One histogram's series for [`write_histogram`]: cumulative counts per upper bound.
pub struct Histogram<'a> {
    /// Upper bounds, seconds (`+Inf` implied).
    pub bounds: &'a [f64],
    /// Observations at or below each bound.
    pub buckets: &'a [u64],
    /// Sum of the observations.
    pub sum: f64,
    /// Observations.
    pub count: u64,
}

/// Writes the `_bucket`, `_sum` and `_count` lines of histogram `name` with `labels`
/// (`key="value",…`, without braces).
pub fn write_histogram(o: &mut String, name: &str, labels: &str, h: &Histogram<'_>) {
    // Writing into a String cannot fail; the results are ignored deliberately.
    for (n, le) in h.buckets.iter().zip(h.bounds) {
        let _ = writeln!(o, "{name}_bucket{{{labels},le=\"{le}\"}} {n}");
    }
    let _ = writeln!(o, "{name}_bucket{{{labels},le=\"+Inf\"}} {}", h.count);
    let _ = writeln!(o, "{name}_sum{{{labels}}} {}", h.sum);
    let _ = writeln!(o, "{name}_count{{{labels}}} {}", h.count);
}

/// Route label of requests that matched no route (keeps label cardinality bounded).
pub const UNMATCHED_ROUTE: &str = "unmatched";

/// Methods labelled by name; any other method is labelled [`OTHER_METHOD`], so a client
/// cannot grow the exposition with made-up methods (issue #16 item 3).
pub const KNOWN_METHODS: [&str; 7] = ["GET", "HEAD", "POST", "PUT", "DELETE", "PATCH", "OPTIONS"];

/// Method label of every method not in [`KNOWN_METHODS`].
pub const OTHER_METHOD: &str = "other";

/// The method label of `method`: itself when known, else [`OTHER_METHOD`].
pub fn method_label(method: &str) -> &'static str {
    KNOWN_METHODS.iter().find(|m| **m == method).copied().unwrap_or(OTHER_METHOD)
}

#[derive(Debug, Default, Clone)]
struct RouteStats {
    by_status: BTreeMap<u16, u64>,
    buckets: [u64; LATENCY_BUCKETS_S.len()],
    count: u64,
    sum_s: f64,
}

/// Per-route HTTP counters.
#[derive(Debug, Default)]
pub struct HttpMetrics {
    routes: Mutex<BTreeMap<(&'static str, String), RouteStats>>,
    connections: ConnectionCounters,
}

/// Connection counters of the accept loop ([`super::listen`]).
#[derive(Debug, Default)]
pub struct ConnectionCounters {
    /// Connections open now.
    pub open: std::sync::atomic::AtomicU64,
    /// Connections accepted since start.
    pub accepted: std::sync::atomic::AtomicU64,
    /// Connections refused at the limits (total or per client).
    pub refused: std::sync::atomic::AtomicU64,
    /// Connections closed for a header-read, idle or write-stall timeout.
    pub timed_out: std::sync::atomic::AtomicU64,
    /// Requests refused by the connection guard as malformed or too large.
    pub rejected_requests: std::sync::atomic::AtomicU64,
}

/// Store figures for `/metrics`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StoreFigures {
    /// Scenes stored.
    pub scenes: usize,
    /// Bytes used.
    pub bytes: u64,
}

/// Escapes a label value (`\`, `"` and newline).
fn label(v: &str) -> String {
    v.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n")
}

impl HttpMetrics {
    fn lock(&self) -> MutexGuard<'_, BTreeMap<(&'static str, String), RouteStats>> {
        // Counters stay consistent even if a panic poisoned the lock.
        self.routes.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The connection counters.
    pub fn connections(&self) -> &ConnectionCounters {
        &self.connections
    }

    /// Records one finished request. `route` must be a matched route template or
    /// [`UNMATCHED_ROUTE`] (bounded); `method` is labelled with [`method_label`].
    pub fn record(&self, method: &str, route: &str, status: u16, elapsed: Duration) {
        let mut g = self.lock();
        let s = g.entry((method_label(method), route.to_string())).or_default();
        *s.by_status.entry(status).or_default() += 1;
        let secs = elapsed.as_secs_f64();
        for (b, le) in s.buckets.iter_mut().zip(LATENCY_BUCKETS_S) {
            if secs <= le {
                *b += 1;
            }
        }
        s.count += 1;
        s.sum_s += secs;
    }

    /// Requests recorded for `(method, route)` with `status`.
    pub fn count(&self, method: &str, route: &str, status: u16) -> u64 {
        let g = self.lock();
        g.get(&(method_label(method), route.to_string()))
            .and_then(|s| s.by_status.get(&status).copied())
            .unwrap_or(0)
    }

    /// The whole exposition.
    pub fn render(&self, camera: &LiveStatus, store: Option<StoreFigures>) -> String {
        let mut o = String::new();
        // Writing into a String cannot fail; the results are ignored deliberately.
        let routes = self.lock().clone();
        o.push_str("# HELP glint_http_requests_total HTTP requests by route and status.\n");
        o.push_str("# TYPE glint_http_requests_total counter\n");
        for ((m, r), s) in &routes {
            for (status, n) in &s.by_status {
                let _ = writeln!(
                    o,
                    "glint_http_requests_total{{method=\"{}\",route=\"{}\",status=\"{status}\"}} {n}",
                    label(m),
                    label(r)
                );
            }
        }
        o.push_str("# HELP glint_http_request_duration_seconds HTTP request latency.\n");
        o.push_str("# TYPE glint_http_request_duration_seconds histogram\n");
        for ((m, r), s) in &routes {
            let l = format!("method=\"{}\",route=\"{}\"", label(m), label(r));
            let h = Histogram {
                bounds: &LATENCY_BUCKETS_S,
                buckets: &s.buckets,
                sum: s.sum_s,
                count: s.count,
            };
            write_histogram(&mut o, "glint_http_request_duration_seconds", &l, &h);
        }
        let gauge = |o: &mut String, name: &str, kind: &str, help: &str, v: String| {
            let _ = writeln!(o, "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {v}");
        };
        let c = &self.connections;
        let load = |a: &std::sync::atomic::AtomicU64| {
            a.load(std::sync::atomic::Ordering::Relaxed).to_string()
        };
        gauge(&mut o, "glint_http_connections_open", "gauge", "Open connections.", load(&c.open));
        gauge(
            &mut o,
            "glint_http_connections_accepted_total",
            "counter",
            "Connections accepted.",
            load(&c.accepted),
        );
        gauge(
            &mut o,
            "glint_http_connections_refused_total",
            "counter",
            "Connections refused at the connection limits.",
            load(&c.refused),
        );
        gauge(
            &mut o,
            "glint_http_connections_timed_out_total",
            "counter",
            "Connections closed for a header-read, idle or write-stall timeout.",
            load(&c.timed_out),
        );
        gauge(
            &mut o,
            "glint_http_rejected_requests_total",
            "counter",
            "Requests refused before routing as malformed or too large.",
            load(&c.rejected_requests),
        );
        gauge(
            &mut o,
            "glint_camera_fps",
            "gauge",
            "Camera frames per second.",
            camera.fps.to_string(),
        );
        gauge(
            &mut o,
            "glint_camera_frames_total",
            "counter",
            "Camera frames received.",
            camera.frames_total.to_string(),
        );
        gauge(
            &mut o,
            "glint_camera_dropped_frames_total",
            "counter",
            "Frames dropped by the bounded frame queue.",
            camera.dropped_frames_total.to_string(),
        );
        gauge(
            &mut o,
            "glint_camera_errors_total",
            "counter",
            "Camera errors.",
            camera.errors_total.to_string(),
        );
        let streaming = u8::from(camera.state == crate::camera::CameraState::Streaming);
        gauge(
            &mut o,
            "glint_camera_streaming",
            "gauge",
            "1 while streaming.",
            streaming.to_string(),
        );
        if let Some(s) = store {
            gauge(&mut o, "glint_store_scenes", "gauge", "Scenes stored.", s.scenes.to_string());
            gauge(
                &mut o,
                "glint_store_bytes",
                "gauge",
                "Bytes used by the store.",
                s.bytes.to_string(),
            );
        }
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_is_cumulative() {
        let m = HttpMetrics::default();
        m.record("GET", "/a", 200, Duration::from_millis(3));
        m.record("GET", "/a", 404, Duration::from_secs(10));
        let live = super::super::live::LiveView::new().status(std::time::Instant::now());
        let text = m.render(&live, Some(StoreFigures { scenes: 2, bytes: 10 }));
        assert!(text
            .contains("glint_http_requests_total{method=\"GET\",route=\"/a\",status=\"404\"} 1"));
        assert!(text.contains("_bucket{method=\"GET\",route=\"/a\",le=\"0.001\"} 0"));
        assert!(text.contains("_bucket{method=\"GET\",route=\"/a\",le=\"0.005\"} 1"));
        assert!(text.contains("_bucket{method=\"GET\",route=\"/a\",le=\"+Inf\"} 2"));
        assert!(text.contains("glint_store_bytes 10"));
        assert_eq!(m.count("GET", "/a", 200), 1);
    }

    /// Issue #16 item 3: made-up methods share one label, so the exposition stays bounded.
    #[test]
    fn unknown_methods_share_one_label() {
        let m = HttpMetrics::default();
        let live = super::super::live::LiveView::new().status(std::time::Instant::now());
        m.record("GET", UNMATCHED_ROUTE, 404, Duration::from_millis(1));
        let before = m.render(&live, None).len();
        for i in 0..50 {
            let method = format!("X{}", "A".repeat(50_000 + i));
            m.record(&method, UNMATCHED_ROUTE, 405, Duration::from_millis(1));
        }
        let text = m.render(&live, None);
        assert!(text.contains(r#"method="other",route="unmatched",status="405"} 50"#), "{text}");
        assert!(text.len() < before + 2048, "{} -> {}", before, text.len());
        assert_eq!(method_label("DELETE"), "DELETE");
        assert_eq!(method_label("get"), OTHER_METHOD);
    }
}
