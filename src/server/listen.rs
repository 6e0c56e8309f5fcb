//! The daemon's accept loop (issue #16 item 4): HTTP/1.1 connections through the connection
//! guard ([`super::gate`]), at most `max_connections` open and `max_connections_per_client`
//! from one address, each served by hyper with the router. A connection over a limit gets a
//! JSON 503 (`too_many_connections`, `Retry-After`) and is closed at once, so idle or
//! slow clients cannot starve the others (nor exhaust the process's file descriptors:
//! `LimitNOFILE` in the systemd unit is sized above the limit). Graceful shutdown stops
//! accepting and lets every connection finish its request under way.

use std::collections::HashMap;
use std::convert::Infallible;
use std::future::Future;
use std::net::{IpAddr, SocketAddr};
use std::pin::Pin;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use axum::body::Body;
use axum::http::{Request, Response};
use axum::Router;
use hyper::body::Incoming;
use hyper_util::rt::TokioIo;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;
use tokio::task::JoinSet;
use tower_service::Service;

use super::error::ApiError;
use super::gate::{ConnLimits, ConnShared, Ending, GatedIo, InFlight};
use super::metrics::HttpMetrics;

/// Pause after an accept error that is not about one connection (out of file descriptors):
/// the loop does not spin while the condition lasts.
pub const ACCEPT_ERROR_BACKOFF: Duration = Duration::from_millis(100);
/// `Retry-After` of a connection refused at the limits, seconds.
pub const REFUSED_RETRY_AFTER_S: u64 = 1;

/// Limits of the accept loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ListenLimits {
    /// Most connections open at once.
    pub max_connections: usize,
    /// Most connections open at once from one client address.
    pub max_connections_per_client: usize,
    /// Per-connection limits.
    pub conn: ConnLimits,
}

/// Open connections per client address.
#[derive(Debug, Default)]
struct Open {
    total: usize,
    by_client: HashMap<IpAddr, usize>,
}

#[derive(Debug, Clone, Default)]
struct Counts(Arc<Mutex<Open>>);

impl Counts {
    fn lock(&self) -> MutexGuard<'_, Open> {
        // A poisoned lock only means a panic elsewhere; the counts stay valid.
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Takes a slot for `ip`, or `None` at a limit.
    fn admit(&self, ip: IpAddr, limits: &ListenLimits) -> Option<Slot> {
        let mut g = self.lock();
        let mine = g.by_client.get(&ip).copied().unwrap_or(0);
        if g.total >= limits.max_connections || mine >= limits.max_connections_per_client {
            return None;
        }
        g.total += 1;
        *g.by_client.entry(ip).or_default() += 1;
        Some(Slot { counts: self.clone(), ip })
    }
}

/// One admitted connection; frees its slot when dropped.
struct Slot {
    counts: Counts,
    ip: IpAddr,
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut g = self.counts.lock();
        g.total = g.total.saturating_sub(1);
        if let Some(n) = g.by_client.get_mut(&self.ip) {
            *n -= 1;
            if *n == 0 {
                g.by_client.remove(&self.ip);
            }
        }
    }
}

/// Whether an accept error concerns only the connection being accepted.
fn is_connection_error(e: &std::io::Error) -> bool {
    use std::io::ErrorKind::{ConnectionAborted, ConnectionRefused, ConnectionReset};
    matches!(e.kind(), ConnectionRefused | ConnectionAborted | ConnectionReset)
}

/// The hyper service of one connection: the router, with the request counted as under way
/// until its response body is dropped.
#[derive(Clone)]
struct ConnService {
    router: Router,
    shared: Arc<ConnShared>,
}

impl hyper::service::Service<Request<Incoming>> for ConnService {
    type Response = Response<Body>;
    type Error = Infallible;
    type Future = Pin<Box<dyn Future<Output = Result<Response<Body>, Infallible>> + Send>>;

    fn call(&self, req: Request<Incoming>) -> Self::Future {
        let guard = InFlight::enter(&self.shared);
        let mut router = self.router.clone();
        Box::pin(async move {
            let resp = router.call(req.map(Body::new)).await?;
            Ok(resp.map(|b| Body::new(GuardedBody { inner: b, _guard: guard })))
        })
    }
}

/// A response body that keeps its request counted as under way until it is dropped.
struct GuardedBody {
    inner: Body,
    _guard: InFlight,
}

impl http_body::Body for GuardedBody {
    type Data = axum::body::Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}

/// Refuses a connection over the limits: a JSON 503 if the socket takes it right away, then
/// close.
fn refuse(stream: &TcpStream) {
    let bytes =
        ApiError::TooManyConnections { retry_after_s: REFUSED_RETRY_AFTER_S }.http1_response();
    // Best effort: a full socket buffer just gets the close.
    let _ = stream.try_write(&bytes);
}

/// Resolves once `shutdown` is (or was) set, or its sender is gone.
async fn stopped(shutdown: &mut watch::Receiver<bool>) {
    // The borrow the wait returns is dropped at once: it must not live across an await.
    let _ = shutdown.wait_for(|stop| *stop).await;
}

/// Serves one admitted connection to its end (or until `shutdown`, then gracefully).
async fn serve_connection(
    stream: TcpStream,
    router: Router,
    limits: ConnLimits,
    metrics: Arc<HttpMetrics>,
    mut shutdown: watch::Receiver<bool>,
) {
    let _ = stream.set_nodelay(true);
    let shared = Arc::new(ConnShared::default());
    let io = GatedIo::new(stream, limits, shared.clone());
    let service = ConnService { router, shared: shared.clone() };
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder.keep_alive(true).header_read_timeout(None);
    let conn = builder.serve_connection(TokioIo::new(io), service);
    tokio::pin!(conn);
    let result = tokio::select! {
        r = conn.as_mut() => r,
        () = stopped(&mut shutdown) => {
            conn.as_mut().graceful_shutdown();
            conn.as_mut().await
        }
    };
    let c = metrics.connections();
    match shared.ending() {
        Some(Ending::TimedOut) => c.timed_out.fetch_add(1, Ordering::Relaxed),
        Some(Ending::Refused) => c.rejected_requests.fetch_add(1, Ordering::Relaxed),
        None => 0,
    };
    if let Err(e) = result {
        tracing::debug!("connection ended: {e}");
    }
}

/// Accepts connections on `listener` and serves `router` on them until `shutdown` turns
/// true; then waits for the open connections to finish (the caller bounds that wait).
pub async fn serve(
    listener: TcpListener,
    router: Router,
    limits: ListenLimits,
    metrics: Arc<HttpMetrics>,
    shutdown: watch::Receiver<bool>,
) {
    let counts = Counts::default();
    let mut tasks = JoinSet::new();
    let mut stop = shutdown.clone();
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            () = stopped(&mut stop) => break,
        };
        // Reap finished connections so the set stays as large as what is open.
        while tasks.try_join_next().is_some() {}
        let (stream, peer): (TcpStream, SocketAddr) = match accepted {
            Ok(a) => a,
            Err(e) if is_connection_error(&e) => continue,
            Err(e) => {
                tracing::warn!("accepting connections: {e}; retrying in {ACCEPT_ERROR_BACKOFF:?}");
                tokio::time::sleep(ACCEPT_ERROR_BACKOFF).await;
                continue;
            }
        };
        let Some(slot) = counts.admit(peer.ip(), &limits) else {
            metrics.connections().refused.fetch_add(1, Ordering::Relaxed);
            refuse(&stream);
            continue;
        };
        let c = metrics.connections();
        c.accepted.fetch_add(1, Ordering::Relaxed);
        c.open.fetch_add(1, Ordering::Relaxed);
        let (router, metrics, shutdown) = (router.clone(), metrics.clone(), shutdown.clone());
        let conn = limits.conn;
        tasks.spawn(async move {
            let _slot = slot;
            serve_connection(stream, router, conn, metrics.clone(), shutdown).await;
            metrics.connections().open.fetch_sub(1, Ordering::Relaxed);
        });
    }
    drop(listener);
    while tasks.join_next().await.is_some() {}
}
