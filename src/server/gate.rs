//! The connection guard: an I/O wrapper between the socket and the HTTP library that reads
//! every request head first (issue #16 items 4 and 10).
//!
//! - **Heads are checked before hyper sees them**, with the parser hyper uses (`httparse`)
//!   and tighter limits than hyper's: a malformed head is a 400, a long target a 414, too
//!   many or too large header fields a 431, each with the API's JSON error body
//!   ([`ApiError::http1_response`]); hyper itself would answer those with empty bodies.
//!   Bodies are framed (`Content-Length`, chunked) only to find where the next head starts.
//! - **Timeouts**: a head must arrive within `header_read_timeout` of its first byte (or of
//!   the connection's start), else 408 and close (slowloris); a connection without a request
//!   under way is closed after `idle_timeout`; a write stalled that long (a client that does
//!   not read) fails the connection.
//!
//! The refusal is written when hyper closes the connection, after the responses to the
//! requests before it: the guard hands hyper the bytes up to the bad head, then end of
//! stream once nothing is in flight ([`InFlight`]), then writes the error on shutdown.

use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Waker};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::time::{Instant, Sleep};

use super::error::ApiError;

/// Bytes read from the socket at a time.
const READ_CHUNK: usize = 8 * 1024;
/// Longest chunk-size line of a chunked body (size, extensions), bytes.
const MAX_CHUNK_LINE: usize = 1024;
/// After a refusal, how long the guard keeps reading (and discarding) what the client still
/// sends, so closing does not reset the connection before the client has read the answer.
const LINGER: Duration = Duration::from_secs(1);
/// Most bytes discarded while lingering.
const LINGER_MAX_BYTES: usize = 1024 * 1024;

/// Per-connection limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnLimits {
    /// Longest wait for a complete request head, from its first byte (or the connection's
    /// start for the first request).
    pub header_read_timeout: Duration,
    /// Longest time a connection may sit with no request under way, and a write may stall.
    pub idle_timeout: Duration,
    /// Largest request head (request line and header fields), bytes.
    pub max_head_bytes: usize,
    /// Most header fields in a head.
    pub max_headers: usize,
    /// Longest request target, bytes.
    pub max_uri_bytes: usize,
}

/// What one connection's guard and its service share: requests under way.
#[derive(Debug)]
pub struct ConnShared {
    in_flight: AtomicUsize,
    reader: Mutex<Option<Waker>>,
    /// When the last request under way ended (the idle period starts then).
    last_done: Mutex<Instant>,
    /// Why the connection ended early, if it did.
    ending: Mutex<Option<Ending>>,
}

impl Default for ConnShared {
    fn default() -> Self {
        Self {
            in_flight: AtomicUsize::new(0),
            reader: Mutex::new(None),
            last_done: Mutex::new(Instant::now()),
            ending: Mutex::new(None),
        }
    }
}

impl ConnShared {
    /// Why the connection ended early, if it did.
    pub fn ending(&self) -> Option<Ending> {
        *self.ending.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn set_ending(&self, e: Ending) {
        *self.ending.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(e);
    }

    fn last_done(&self) -> Instant {
        *self.last_done.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn wake_reader(&self) {
        let w = self.reader.lock().unwrap_or_else(std::sync::PoisonError::into_inner).take();
        if let Some(w) = w {
            w.wake();
        }
    }

    fn park_reader(&self, cx: &Context<'_>) {
        *self.reader.lock().unwrap_or_else(std::sync::PoisonError::into_inner) =
            Some(cx.waker().clone());
    }

    fn busy(&self) -> bool {
        self.in_flight.load(Ordering::Acquire) > 0
    }
}

/// Held from a request's arrival until its response body is dropped (sent or abandoned).
#[derive(Debug)]
pub struct InFlight(Arc<ConnShared>);

impl InFlight {
    /// Counts a request as under way on `shared`'s connection.
    pub fn enter(shared: &Arc<ConnShared>) -> Self {
        shared.in_flight.fetch_add(1, Ordering::AcqRel);
        Self(shared.clone())
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        *self.0.last_done.lock().unwrap_or_else(std::sync::PoisonError::into_inner) =
            Instant::now();
        self.0.in_flight.fetch_sub(1, Ordering::AcqRel);
        self.0.wake_reader();
    }
}

/// Where the framer is in the client's byte stream.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Framing {
    /// Expecting a request head.
    Head,
    /// This many body bytes left.
    Body(u64),
    /// A chunked body: expecting a chunk-size line.
    ChunkSize,
    /// Chunk data left, then its CRLF.
    ChunkData(u64),
    /// The CRLF after chunk data: this many bytes of it left.
    ChunkDataEnd(u8),
    /// Trailer fields after the last chunk, until an empty line.
    Trailer,
}

/// The body framing of a valid head, or why it is refused (the rules hyper applies, stricter
/// where they are ambiguous: both `Content-Length` and `Transfer-Encoding` is refused).
fn body_framing(req: &httparse::Request<'_, '_>) -> Result<Framing, ApiError> {
    let bad = |m: &str| ApiError::BadRequest { message: format!("malformed request: {m}") };
    let mut length: Option<u64> = None;
    let mut chunked = false;
    let mut te = false;
    for h in req.headers.iter() {
        if h.name.eq_ignore_ascii_case("content-length") {
            let text = std::str::from_utf8(h.value).map_err(|_| bad("invalid Content-Length"))?;
            for part in text.split(',') {
                let part = part.trim();
                if part.is_empty() || !part.bytes().all(|b| b.is_ascii_digit()) {
                    return Err(bad("invalid Content-Length"));
                }
                let n: u64 = part.parse().map_err(|_| bad("invalid Content-Length"))?;
                if length.is_some_and(|l| l != n) {
                    return Err(bad("conflicting Content-Length"));
                }
                length = Some(n);
            }
        } else if h.name.eq_ignore_ascii_case("transfer-encoding") {
            te = true;
            let text =
                std::str::from_utf8(h.value).map_err(|_| bad("invalid Transfer-Encoding"))?;
            chunked = text
                .rsplit(',')
                .next()
                .is_some_and(|last| last.trim().eq_ignore_ascii_case("chunked"));
        }
    }
    if te {
        if length.is_some() {
            return Err(bad("both Content-Length and Transfer-Encoding"));
        }
        if req.version == Some(0) || !chunked {
            return Err(bad("unsupported Transfer-Encoding"));
        }
        return Ok(Framing::ChunkSize);
    }
    Ok(match length {
        Some(n) if n > 0 => Framing::Body(n),
        _ => Framing::Head,
    })
}

/// Checks one complete head; its body framing.
fn check_head(req: &httparse::Request<'_, '_>, limits: &ConnLimits) -> Result<Framing, ApiError> {
    let path = req.path.unwrap_or_default();
    if path.len() > limits.max_uri_bytes {
        return Err(ApiError::UriTooLong);
    }
    if path.parse::<axum::http::Uri>().is_err() {
        return Err(ApiError::BadRequest { message: "malformed request: invalid target".into() });
    }
    if req.method.is_some_and(|m| axum::http::Method::from_bytes(m.as_bytes()).is_err()) {
        return Err(ApiError::BadRequest { message: "malformed request: invalid method".into() });
    }
    body_framing(req)
}

/// Outcome of scanning buffered bytes.
enum Scan {
    /// The bytes up to here are complete units hyper may read; more are needed after them.
    Upto(usize),
    /// The head starting at `at` is refused.
    Refused { at: usize, error: ApiError },
}

/// The client's byte stream cut into heads and bodies. A head is parsed once, when its end
/// (an empty line) has arrived: a head trickling in byte by byte costs linear time.
#[derive(Debug, Clone)]
struct Framer {
    framing: Framing,
    /// Bytes of the current partial head already searched for its end.
    searched: usize,
    /// Whether the current partial head's request line is complete.
    line_done: bool,
}

fn bad_request(m: &str) -> ApiError {
    ApiError::BadRequest { message: format!("malformed request: {m}") }
}

impl Framer {
    fn new() -> Self {
        Self { framing: Framing::Head, searched: 0, line_done: false }
    }

    fn at_head(&self) -> bool {
        self.framing == Framing::Head
    }

    /// Where the head in `rest` ends (after its empty line), searching only new bytes.
    fn head_end(&mut self, rest: &[u8]) -> Option<usize> {
        let from = self.searched.saturating_sub(3);
        let lf_lf = rest[from..].windows(2).position(|w| w == b"\n\n").map(|p| from + p + 2);
        let lf_crlf = rest[from..].windows(3).position(|w| w == b"\n\r\n").map(|p| from + p + 3);
        let found = match (lf_lf, lf_crlf) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        if !self.line_done {
            self.line_done = rest[self.searched.min(rest.len())..].contains(&b'\n');
        }
        self.searched = rest.len();
        found
    }

    /// Advances over `buf[from..]`.
    fn scan(&mut self, buf: &[u8], mut from: usize, limits: &ConnLimits) -> Scan {
        loop {
            let rest = &buf[from..];
            if rest.is_empty() {
                return Scan::Upto(from);
            }
            match self.framing.clone() {
                Framing::Head => {
                    let Some(end) = self.head_end(rest) else {
                        if !self.line_done && rest.len() > limits.max_uri_bytes + MAX_CHUNK_LINE {
                            return Scan::Refused { at: from, error: ApiError::UriTooLong };
                        }
                        if rest.len() > limits.max_head_bytes {
                            return Scan::Refused { at: from, error: ApiError::HeadersTooLarge };
                        }
                        return Scan::Upto(from);
                    };
                    if end > limits.max_head_bytes {
                        return Scan::Refused { at: from, error: ApiError::HeadersTooLarge };
                    }
                    let mut headers = vec![httparse::EMPTY_HEADER; limits.max_headers];
                    let mut req = httparse::Request::new(&mut headers);
                    let framing = match req.parse(&rest[..end]) {
                        Ok(httparse::Status::Complete(_)) => check_head(&req, limits),
                        // Blank lines before a request line: skipped whole.
                        Ok(httparse::Status::Partial)
                            if rest[..end].iter().all(|b| b.is_ascii_whitespace()) =>
                        {
                            Ok(Framing::Head)
                        }
                        Ok(httparse::Status::Partial) => Err(bad_request("incomplete head")),
                        Err(httparse::Error::TooManyHeaders) => Err(ApiError::HeadersTooLarge),
                        Err(e) => Err(bad_request(&e.to_string())),
                    };
                    match framing {
                        Ok(f) => self.framing = f,
                        Err(error) => return Scan::Refused { at: from, error },
                    }
                    self.searched = 0;
                    self.line_done = false;
                    from += end;
                }
                Framing::Body(n) => {
                    let take = (rest.len() as u64).min(n);
                    from += take as usize;
                    self.framing = if take == n { Framing::Head } else { Framing::Body(n - take) };
                }
                Framing::ChunkSize | Framing::Trailer => {
                    let Some(end) = rest.iter().take(MAX_CHUNK_LINE + 1).position(|&b| b == b'\n')
                    else {
                        if rest.len() > MAX_CHUNK_LINE {
                            return Scan::Refused {
                                at: from,
                                error: bad_request("chunk line too long"),
                            };
                        }
                        return Scan::Upto(from);
                    };
                    let line = &rest[..end];
                    let line = line.strip_suffix(b"\r").unwrap_or(line);
                    if self.framing == Framing::Trailer {
                        if line.is_empty() {
                            self.framing = Framing::Head;
                        }
                    } else {
                        let size = line.split(|&b| b == b';').next().unwrap_or_default();
                        let size = std::str::from_utf8(size)
                            .ok()
                            .and_then(|t| u64::from_str_radix(t.trim(), 16).ok());
                        self.framing = match size {
                            Some(0) => Framing::Trailer,
                            Some(n) => Framing::ChunkData(n),
                            None => {
                                return Scan::Refused {
                                    at: from,
                                    error: bad_request("invalid chunk size"),
                                }
                            }
                        };
                    }
                    from += end + 1;
                }
                Framing::ChunkData(n) => {
                    let take = (rest.len() as u64).min(n);
                    from += take as usize;
                    self.framing = if take == n {
                        Framing::ChunkDataEnd(2)
                    } else {
                        Framing::ChunkData(n - take)
                    };
                }
                Framing::ChunkDataEnd(k) => {
                    let take = rest.len().min(usize::from(k));
                    let want = &b"\r\n"[2 - usize::from(k)..][..take];
                    if &rest[..take] != want {
                        return Scan::Refused {
                            at: from,
                            error: bad_request("chunk not ended by CRLF"),
                        };
                    }
                    from += take;
                    let left = k - take as u8;
                    self.framing =
                        if left == 0 { Framing::ChunkSize } else { Framing::ChunkDataEnd(left) };
                }
            }
        }
    }
}

/// Cuts a client byte stream into requests as the guard does: how many leading bytes are
/// complete, accepted requests, or the refusal of the first bad head. The guard's parser,
/// exposed for the fuzz harness (`glint-fuzz http-framing`) and tests.
///
/// # Errors
/// The refusal ([`ApiError::BadRequest`], [`ApiError::UriTooLong`],
/// [`ApiError::HeadersTooLarge`]).
pub fn split_requests(bytes: &[u8], limits: &ConnLimits) -> Result<usize, ApiError> {
    match Framer::new().scan(bytes, 0, limits) {
        Scan::Upto(n) => Ok(n),
        Scan::Refused { error, .. } => Err(error),
    }
}

/// Why a connection ended early (for the counters).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// A header-read, idle or write-stall timeout.
    TimedOut,
    /// A request head was refused.
    Refused,
}

/// The guarded socket (see the module docs).
pub struct GatedIo<S> {
    inner: S,
    limits: ConnLimits,
    shared: Arc<ConnShared>,
    /// Bytes read from the socket and not yet handed to hyper.
    buf: Vec<u8>,
    /// `buf[..ready]` is complete, checked units hyper may read.
    ready: usize,
    framer: Framer,
    /// The refusal to write on shutdown, and how much of it is written.
    refusal: Option<(Vec<u8>, usize)>,
    /// The socket reached end of stream.
    eof: bool,
    /// No byte of any request yet (the first head's timeout runs from the start).
    fresh: bool,
    /// When the current partial head's first byte arrived (or the connection started).
    since: Instant,
    read_timer: Pin<Box<Sleep>>,
    write_timer: Pin<Box<Sleep>>,
    /// A write is pending since this instant.
    write_pending_since: Option<Instant>,
    /// After a refusal's write side closed: bytes discarded so far.
    lingered: Option<usize>,
}

impl<S> GatedIo<S> {
    /// Guards `inner` with `limits`; `shared` is the connection's state the service updates.
    pub fn new(inner: S, limits: ConnLimits, shared: Arc<ConnShared>) -> Self {
        let now = Instant::now();
        Self {
            inner,
            limits,
            shared,
            buf: Vec::new(),
            ready: 0,
            framer: Framer::new(),
            refusal: None,
            eof: false,
            fresh: true,
            since: now,
            read_timer: Box::pin(tokio::time::sleep_until(now + limits.header_read_timeout)),
            write_timer: Box::pin(tokio::time::sleep_until(now + limits.idle_timeout)),
            write_pending_since: None,
            lingered: None,
        }
    }

    fn reject(&mut self, error: &ApiError, ending: Ending) {
        if self.refusal.is_none() {
            self.refusal = Some((error.http1_response(), 0));
            self.shared.set_ending(ending);
        }
    }

    /// The read deadline now, if one applies.
    fn read_deadline(&self) -> Option<Instant> {
        if self.shared.busy() {
            return None; // a request is under way: the request timeout bounds it
        }
        let partial_head = self.framer.at_head() && self.buf.len() > self.ready;
        if partial_head || self.fresh {
            Some(self.since + self.limits.header_read_timeout)
        } else if self.framer.at_head() {
            Some(self.since.max(self.shared.last_done()) + self.limits.idle_timeout)
        } else {
            None // mid-body: hyper's reads and the request timeout bound it
        }
    }
}

impl<S: AsyncRead + Unpin> AsyncRead for GatedIo<S> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        out: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = &mut *self;
        loop {
            if this.ready > 0 {
                let n = this.ready.min(out.remaining());
                out.put_slice(&this.buf[..n]);
                this.buf.drain(..n);
                this.ready -= n;
                return Poll::Ready(Ok(()));
            }
            if this.refusal.is_some() || this.eof {
                // End of stream only once earlier responses are done: hyper drops a request
                // under way when its connection's read side ends. Mid-body, the request is
                // incomplete anyway: it ends now.
                if this.shared.busy() && this.framer.at_head() {
                    this.shared.park_reader(cx);
                    if this.shared.busy() {
                        return Poll::Pending;
                    }
                }
                return Poll::Ready(Ok(()));
            }
            let was_idle = !this.shared.busy() && this.buf.is_empty();
            let start = this.buf.len();
            this.buf.resize(start + READ_CHUNK, 0);
            let mut rb = ReadBuf::new(&mut this.buf[start..]);
            let polled = Pin::new(&mut this.inner).poll_read(cx, &mut rb);
            let got = rb.filled().len();
            this.buf.truncate(start + got);
            match polled {
                Poll::Ready(Ok(())) if got == 0 => {
                    this.eof = true;
                    // A partial head at the end is an abandoned request: nothing to answer.
                    this.buf.truncate(this.ready);
                }
                Poll::Ready(Ok(())) => {
                    if was_idle || this.fresh {
                        this.since = Instant::now();
                    }
                    this.fresh = false;
                    match this.framer.scan(&this.buf, this.ready, &this.limits) {
                        Scan::Upto(n) => this.ready = n,
                        Scan::Refused { at, error } => {
                            this.ready = at;
                            this.buf.truncate(at);
                            if this.framer.at_head() {
                                this.reject(&error, Ending::Refused);
                            } else {
                                // A malformed body: the request's handler answers its
                                // unreadable body itself.
                                this.eof = true;
                                this.shared.set_ending(Ending::Refused);
                            }
                        }
                    }
                }
                Poll::Ready(Err(e)) => return Poll::Ready(Err(e)),
                Poll::Pending => {
                    let Some(deadline) = this.read_deadline() else {
                        this.shared.park_reader(cx);
                        return Poll::Pending;
                    };
                    // Re-check once a request under way ends (its deadline starts then).
                    this.shared.park_reader(cx);
                    if this.read_timer.deadline() != deadline {
                        this.read_timer.as_mut().reset(deadline);
                    }
                    if this.read_timer.as_mut().poll(cx).is_pending() {
                        return Poll::Pending;
                    }
                    if this.framer.at_head() && this.buf.len() > this.ready {
                        this.buf.truncate(this.ready);
                        this.reject(&ApiError::HeaderTimeout, Ending::TimedOut);
                    } else {
                        // Silent or idle: close without an answer.
                        this.eof = true;
                        this.shared.set_ending(Ending::TimedOut);
                    }
                }
            }
        }
    }
}

impl<S> GatedIo<S> {
    /// Tracks a pending write; an error once it stalled for the idle timeout.
    fn stalled(&mut self, cx: &mut Context<'_>) -> Option<io::Error> {
        let now = Instant::now();
        let since = *self.write_pending_since.get_or_insert(now);
        let deadline = since + self.limits.idle_timeout;
        if self.write_timer.deadline() != deadline {
            self.write_timer.as_mut().reset(deadline);
        }
        if self.write_timer.as_mut().poll(cx).is_ready() {
            self.shared.set_ending(Ending::TimedOut);
            return Some(io::Error::new(io::ErrorKind::TimedOut, "write stalled"));
        }
        None
    }

    /// A write-side poll of the socket, bounded by the stall timeout.
    fn guard_write<T>(
        &mut self,
        cx: &mut Context<'_>,
        polled: Poll<io::Result<T>>,
    ) -> Poll<io::Result<T>> {
        match polled {
            Poll::Pending => match self.stalled(cx) {
                Some(e) => Poll::Ready(Err(e)),
                None => Poll::Pending,
            },
            ready => {
                self.write_pending_since = None;
                ready
            }
        }
    }
}

impl<S: AsyncRead + AsyncWrite + Unpin> AsyncWrite for GatedIo<S> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        data: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = &mut *self;
        let polled = Pin::new(&mut this.inner).poll_write(cx, data);
        this.guard_write(cx, polled)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let this = &mut *self;
        let polled = Pin::new(&mut this.inner).poll_write_vectored(cx, bufs);
        this.guard_write(cx, polled)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = &mut *self;
        let polled = Pin::new(&mut this.inner).poll_flush(cx);
        this.guard_write(cx, polled)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = &mut *self;
        // The refusal goes out last, after every earlier response.
        while let Some((bytes, written)) = &this.refusal {
            if *written >= bytes.len() {
                break;
            }
            let polled = Pin::new(&mut this.inner).poll_write(cx, &bytes[*written..]);
            match this.guard_write(cx, polled) {
                Poll::Ready(Ok(0)) => break,
                Poll::Ready(Ok(n)) => {
                    if let Some((_, written)) = this.refusal.as_mut() {
                        *written += n;
                    }
                }
                Poll::Ready(Err(e)) => return Poll::Ready(Err(e)),
                Poll::Pending => return Poll::Pending,
            }
        }
        if this.refusal.is_none() {
            return Pin::new(&mut this.inner).poll_shutdown(cx);
        }
        if this.lingered.is_none() {
            std::task::ready!(Pin::new(&mut this.inner).poll_flush(cx))?;
            std::task::ready!(Pin::new(&mut this.inner).poll_shutdown(cx))?;
            this.lingered = Some(0);
            this.read_timer.as_mut().reset(Instant::now() + LINGER);
        }
        // Read what the client still sends until it closes, the cap, or the linger time.
        let mut scratch = [0u8; READ_CHUNK];
        loop {
            let done = this.lingered.unwrap_or(LINGER_MAX_BYTES);
            if done >= LINGER_MAX_BYTES || this.read_timer.as_mut().poll(cx).is_ready() {
                return Poll::Ready(Ok(()));
            }
            let mut rb = ReadBuf::new(&mut scratch);
            match Pin::new(&mut this.inner).poll_read(cx, &mut rb) {
                Poll::Ready(Ok(())) if rb.filled().is_empty() => return Poll::Ready(Ok(())),
                Poll::Ready(Ok(())) => this.lingered = Some(done + rb.filled().len()),
                Poll::Ready(Err(_)) => return Poll::Ready(Ok(())),
                Poll::Pending => return Poll::Pending,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> ConnLimits {
        ConnLimits {
            header_read_timeout: Duration::from_secs(1),
            idle_timeout: Duration::from_secs(1),
            max_head_bytes: 1024,
            max_headers: 8,
            max_uri_bytes: 64,
        }
    }

    fn scan_all(input: &[u8]) -> Result<usize, ApiError> {
        let mut f = Framer::new();
        match f.scan(input, 0, &limits()) {
            Scan::Upto(n) => Ok(n),
            Scan::Refused { error, .. } => Err(error),
        }
    }

    /// Byte by byte, as a slow client sends: the same cut, parsed once per head.
    fn scan_trickled(input: &[u8]) -> Result<usize, ApiError> {
        let mut f = Framer::new();
        let mut ready = 0;
        for end in 1..=input.len() {
            match f.scan(&input[..end], ready, &limits()) {
                Scan::Upto(n) => ready = n,
                Scan::Refused { error, .. } => return Err(error),
            }
        }
        Ok(ready)
    }

    #[test]
    fn complete_requests_and_bodies_are_released_whole() {
        let two = b"GET /a HTTP/1.1\r\nHost: x\r\n\r\nPOST /b HTTP/1.1\r\nContent-Length: 3\r\n\r\nabcGET /c";
        let n = scan_all(two).unwrap();
        assert_eq!(&two[n..], b"GET /c", "the partial third head waits");
        let chunked = b"POST / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n3;x=1\r\nabc\r\n0\r\nT: 1\r\n\r\nGET";
        let n = scan_all(chunked).unwrap();
        assert_eq!(&chunked[n..], b"GET");
        assert_eq!(scan_trickled(two).unwrap(), two.len() - 6);
        assert_eq!(scan_trickled(chunked).unwrap(), chunked.len() - 3);
        // Blank lines between requests are skipped.
        assert_eq!(scan_all(b"\r\nGET / HTTP/1.1\r\n\r\n").unwrap(), 20);
    }

    #[test]
    fn bad_heads_get_their_own_status() {
        let code = |input: &[u8]| scan_all(input).err().map(|e| e.status().as_u16());
        assert_eq!(code(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n"), None);
        assert_eq!(code(b"G\x01T / HTTP/1.1\r\n\r\n"), Some(400));
        assert_eq!(code(b"GET / HTTP/1.1\r\nBad Header: x\r\n\r\n"), Some(400));
        assert_eq!(code(b"GET /\x7f HTTP/1.1\r\n\r\n"), Some(400));
        let long = format!("GET /{} HTTP/1.1\r\n\r\n", "a".repeat(100));
        assert_eq!(code(long.as_bytes()), Some(414));
        let many: String = (0..9).map(|i| format!("H{i}: v\r\n")).collect();
        assert_eq!(code(format!("GET / HTTP/1.1\r\n{many}\r\n").as_bytes()), Some(431));
        let big = format!("GET / HTTP/1.1\r\nH: {}\r\n", "v".repeat(2000));
        assert_eq!(code(big.as_bytes()), Some(431));
        assert_eq!(
            code(b"POST / HTTP/1.1\r\nContent-Length: 1\r\nContent-Length: 2\r\n\r\n"),
            Some(400)
        );
        assert_eq!(
            code(b"POST / HTTP/1.1\r\nContent-Length: 1\r\nTransfer-Encoding: chunked\r\n\r\n"),
            Some(400)
        );
        assert_eq!(code(b"POST / HTTP/1.1\r\nTransfer-Encoding: gzip\r\n\r\n"), Some(400));
        assert_eq!(code(b"POST / HTTP/1.1\r\nContent-Length: -1\r\n\r\n"), Some(400));
        assert_eq!(code(b"POST / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\nzz\r\n"), Some(400));
    }

    #[test]
    fn refusals_are_json_http_responses() {
        let raw = ApiError::HeadersTooLarge.http1_response();
        let text = String::from_utf8(raw).unwrap();
        assert!(text.starts_with("HTTP/1.1 431 Request Header Fields Too Large\r\n"), "{text}");
        assert!(text.contains("content-type: application/json\r\n"));
        assert!(text.contains("connection: close\r\n"));
        let body = text.split("\r\n\r\n").nth(1).unwrap();
        let v: serde_json::Value = serde_json::from_str(body).unwrap();
        assert_eq!(v["error"]["code"], "headers_too_large");
    }
}
