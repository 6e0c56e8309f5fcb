//! `Idempotency-Key` for `POST capture` and `POST picks` (IETF draft
//! `draft-ietf-httpapi-idempotency-key-header`; issue #16 item 7): a client that retries
//! after a timeout or a dropped connection sends the same key and gets the first attempt's
//! result (with `Idempotent-Replayed: true`) instead of a second scene or a second pick.
//!
//! Keys are remembered in memory (not across restarts) for [`IDEMPOTENCY_TTL`], at most
//! [`IDEMPOTENCY_CAPACITY`] of them (the oldest finished ones are forgotten first). Only
//! successful results are kept: after a failure a retry runs again. A retry while the first
//! attempt still runs waits for it. The same key with another body is refused (422).

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use axum::body::Bytes;
use axum::http::{header, HeaderMap, HeaderName, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use tokio::sync::watch;

use super::ApiError;
use crate::hash::fnv1a64;

/// The request header.
pub const IDEMPOTENCY_KEY_HEADER: &str = "idempotency-key";
/// The response header marking a replayed result.
pub const REPLAYED_HEADER: &str = "idempotent-replayed";
/// Longest accepted key, characters (a UUID is 36).
pub const MAX_KEY_LEN: usize = 128;
/// Keys remembered at once.
pub const IDEMPOTENCY_CAPACITY: usize = 1024;
/// How long a finished result is replayed.
pub const IDEMPOTENCY_TTL: Duration = Duration::from_secs(24 * 3600);

/// A finished result: status and JSON body.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stored {
    /// The status of the first answer.
    pub status: StatusCode,
    /// Its JSON body.
    pub body: Bytes,
}

impl Stored {
    /// The answer of a finished attempt.
    pub fn response(&self, replayed: bool) -> Response {
        let mut resp =
            (self.status, [(header::CONTENT_TYPE, "application/json")], self.body.clone())
                .into_response();
        if replayed {
            resp.headers_mut()
                .insert(HeaderName::from_static(REPLAYED_HEADER), HeaderValue::from_static("true"));
        }
        resp
    }
}

enum Slot {
    Running(watch::Receiver<Option<Stored>>),
    Done(Stored),
}

struct Entry {
    fingerprint: u64,
    created: Instant,
    slot: Slot,
}

type Key = (&'static str, String);

#[derive(Default)]
struct Inner {
    entries: HashMap<Key, Entry>,
    order: VecDeque<Key>,
}

/// The remembered keys; cheap to clone.
#[derive(Clone, Default)]
pub struct IdempotencyCache {
    inner: Arc<Mutex<Inner>>,
}

/// What a request with a key should do.
pub(crate) enum Claim {
    /// The first attempt: run, then [`Ticket::finish`].
    Run(Ticket),
    /// A finished attempt: answer with its result.
    Replay(Stored),
    /// An attempt is running: wait for its result.
    Wait(watch::Receiver<Option<Stored>>),
}

/// How a request with an optional key goes on.
pub(crate) enum Begun {
    /// Run the operation; finish the ticket (when there is a key) with its result.
    Run(Option<Ticket>),
    /// An earlier attempt's answer.
    Answered(Response),
}

/// The right (and duty) to run the operation of a key; dropping it unfinished forgets the
/// key so a retry runs again.
pub(crate) struct Ticket {
    cache: IdempotencyCache,
    key: Key,
    tx: watch::Sender<Option<Stored>>,
    done: bool,
}

impl Ticket {
    /// Records the successful result (replayed to later retries) and wakes waiters.
    pub(crate) fn finish(mut self, result: &Stored) {
        self.done = true;
        let mut g = self.cache.lock();
        if let Some(e) = g.entries.get_mut(&self.key) {
            e.slot = Slot::Done(result.clone());
        }
        drop(g);
        self.tx.send_replace(Some(result.clone()));
    }
}

impl Drop for Ticket {
    fn drop(&mut self) {
        if !self.done {
            self.cache.lock().forget(&self.key);
        }
    }
}

impl Inner {
    fn forget(&mut self, key: &Key) {
        self.entries.remove(key);
        self.order.retain(|k| k != key);
    }

    /// Drops expired entries, then the oldest finished ones beyond the capacity.
    fn evict(&mut self, now: Instant) {
        let expired: Vec<Key> = self
            .entries
            .iter()
            .filter(|(_, e)| matches!(e.slot, Slot::Done(_)) && now - e.created > IDEMPOTENCY_TTL)
            .map(|(k, _)| k.clone())
            .collect();
        for k in &expired {
            self.forget(k);
        }
        while self.entries.len() >= IDEMPOTENCY_CAPACITY {
            let Some(pos) = self
                .order
                .iter()
                .position(|k| self.entries.get(k).is_some_and(|e| matches!(e.slot, Slot::Done(_))))
            else {
                break; // all running: keep them, grow past the capacity briefly
            };
            if let Some(k) = self.order.remove(pos) {
                self.entries.remove(&k);
            }
        }
    }
}

/// The request's key, checked: `None` without the header.
///
/// # Errors
/// 400 for an empty, overlong or non-printable key.
pub(crate) fn request_key(headers: &HeaderMap) -> Result<Option<String>, ApiError> {
    let Some(v) = headers.get(IDEMPOTENCY_KEY_HEADER) else { return Ok(None) };
    let bad = || ApiError::BadRequest {
        message: format!("Idempotency-Key must be 1 to {MAX_KEY_LEN} printable ASCII characters"),
    };
    let key = v.to_str().map_err(|_| bad())?.trim();
    if key.is_empty() || key.len() > MAX_KEY_LEN || !key.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(bad());
    }
    Ok(Some(key.to_string()))
}

impl IdempotencyCache {
    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A poisoned lock only means a panic elsewhere; the map stays valid.
        self.inner.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Claims `key` on `route` for a request with `body`.
    ///
    /// # Errors
    /// [`ApiError::IdempotencyKeyReused`] when the key came with another body.
    pub(crate) fn claim(
        &self,
        route: &'static str,
        key: String,
        body: &[u8],
    ) -> Result<Claim, ApiError> {
        let fingerprint = fnv1a64(body);
        let key = (route, key);
        let mut g = self.lock();
        let now = Instant::now();
        g.evict(now);
        if let Some(e) = g.entries.get(&key) {
            if e.fingerprint != fingerprint {
                return Err(ApiError::IdempotencyKeyReused);
            }
            return Ok(match &e.slot {
                Slot::Done(s) => Claim::Replay(s.clone()),
                Slot::Running(rx) => Claim::Wait(rx.clone()),
            });
        }
        let (tx, rx) = watch::channel(None);
        g.entries.insert(key.clone(), Entry { fingerprint, created: now, slot: Slot::Running(rx) });
        g.order.push_back(key.clone());
        drop(g);
        Ok(Claim::Run(Ticket { cache: self.clone(), key, tx, done: false }))
    }

    /// Resolves the key of a request: run it (with the ticket, `None` without a key), or
    /// answer with an earlier attempt's result (replayed, or waited for).
    ///
    /// # Errors
    /// As [`IdempotencyCache::claim`].
    pub(crate) async fn begin(
        &self,
        route: &'static str,
        key: Option<String>,
        body: &[u8],
    ) -> Result<Begun, ApiError> {
        let Some(key) = key else { return Ok(Begun::Run(None)) };
        loop {
            match self.claim(route, key.clone(), body)? {
                Claim::Run(t) => return Ok(Begun::Run(Some(t))),
                Claim::Replay(s) => return Ok(Begun::Answered(s.response(true))),
                Claim::Wait(mut rx) => {
                    // Finished: replay. Failed (sender dropped unfinished): claim again.
                    let _ = rx.wait_for(Option::is_some).await;
                    let done = rx.borrow().clone();
                    if let Some(s) = done {
                        return Ok(Begun::Answered(s.response(true)));
                    }
                }
            }
        }
    }

    /// Keys remembered now (tests).
    pub fn len(&self) -> usize {
        self.lock().entries.len()
    }

    /// Whether no key is remembered.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stored(n: u8) -> Stored {
        Stored { status: StatusCode::CREATED, body: Bytes::from(vec![n]) }
    }

    #[test]
    fn a_finished_key_replays_and_another_body_is_refused() {
        let c = IdempotencyCache::default();
        let Ok(Claim::Run(t)) = c.claim("capture", "k".into(), b"{}") else { panic!() };
        assert!(matches!(c.claim("capture", "k".into(), b"{}"), Ok(Claim::Wait(_))));
        t.finish(&stored(1));
        match c.claim("capture", "k".into(), b"{}") {
            Ok(Claim::Replay(s)) => assert_eq!(s, stored(1)),
            _ => panic!("not replayed"),
        }
        assert!(matches!(
            c.claim("capture", "k".into(), b"{\"note\":1}"),
            Err(ApiError::IdempotencyKeyReused)
        ));
        // Another route is another key space.
        assert!(matches!(c.claim("picks", "k".into(), b"{}"), Ok(Claim::Run(_))));
    }

    #[test]
    fn a_failed_attempt_is_forgotten_so_a_retry_runs() {
        let c = IdempotencyCache::default();
        let Ok(Claim::Run(t)) = c.claim("capture", "k".into(), b"") else { panic!() };
        drop(t);
        assert!(c.is_empty());
        assert!(matches!(c.claim("capture", "k".into(), b""), Ok(Claim::Run(_))));
    }

    #[test]
    fn the_cache_is_bounded() {
        let c = IdempotencyCache::default();
        for i in 0..IDEMPOTENCY_CAPACITY + 10 {
            let Ok(Claim::Run(t)) = c.claim("capture", i.to_string(), b"") else { panic!() };
            t.finish(&stored(0));
        }
        assert!(c.len() <= IDEMPOTENCY_CAPACITY, "{}", c.len());
    }

    #[test]
    fn keys_are_checked() {
        let mut h = HeaderMap::new();
        assert_eq!(request_key(&h).unwrap(), None);
        h.insert(IDEMPOTENCY_KEY_HEADER, HeaderValue::from_static("  abc-1 "));
        assert_eq!(request_key(&h).unwrap().as_deref(), Some("abc-1"));
        for bad in ["", "a b", &"x".repeat(MAX_KEY_LEN + 1)] {
            h.insert(IDEMPOTENCY_KEY_HEADER, HeaderValue::from_str(bad).unwrap());
            assert!(request_key(&h).is_err(), "{bad:?}");
        }
    }
}
