//! `glint serve`: the daemon around [`super::app`] (DESIGN.md §7).
//!
//! ```text
//! camera thread (blocking Camera calls) ──► FrameQueue (bounded, drops oldest, counts)
//!     ──► pipeline thread ──► LiveView (latest frame, fps, state) ◄── HTTP handlers
//! POST capture ──► FrameCapture (latest frame) ──► SceneRepository ──► SSE broadcast
//! POST picks ──► CameraCommands ──► camera thread: act_out_pick, first frame after it
//!     ──► new scene + pick record ──► SSE broadcast
//! ```
//!
//! A pick is handed to the camera thread with a claim ([`CameraCommand::start`]): the
//! requester waits `pick.frame_timeout` for the thread to take it, then withdraws it; once
//! taken it waits for the result however long the pick takes. So a pick is either never
//! acted out (and the client is told) or acted out and recorded, never acted out and lost
//! (issue #16 item 1). HTTP runs on [`super::listen`] (connection limits and timeouts).
//!
//! Stored scenes (captures and the scene after each pick) go to the reasoning worker thread
//! ([`super::reasoner`]) when the daemon knows the camera's parts ([`serve_with_parts`]). Start-up binds the
//! listener, then tells systemd `READY=1` (when `NOTIFY_SOCKET` is set) and pings the
//! watchdog every `WATCHDOG_USEC / 2`. Shutdown (the `shutdown` future, normally
//! [`shutdown_signal`]) sends `STOPPING=1`, ends event streams, lets open requests drain
//! for `server.drain_timeout_s`, then stops the camera.
//!
//! Wiring in `main.rs`:
//! ```text
//! let config = glint::config::Config::load(&path)?;
//! let camera: Box<dyn Camera> = ...; // sim | replay:DIR | realsense[:SERIAL]
//! let repo: Arc<dyn SceneRepository> = ...; // the sled store
//! let rt = tokio::runtime::Runtime::new()?;
//! rt.block_on(async {
//!     let listener = glint::server::daemon::bind(config.server.listen).await?;
//!     glint::server::daemon::serve(listener, &config, camera, repo, shutdown_signal()).await
//! })?;
//! ```

use std::collections::VecDeque;
use std::ffi::OsStr;
use std::future::Future;
use std::net::SocketAddr;
use std::os::unix::net::UnixDatagram;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tokio::net::TcpListener;

use super::error::ErrorChain;
use super::gate::ConnLimits;
use super::listen::{self, ListenLimits};
use super::live::LiveView;
use super::picks::{CameraControl, CameraControlError, CameraPick, PickCapture};
use super::reasoner::{Reasoner, ReasoningCapture};
use super::repo::SceneRepository;
use super::{app, AppState, HttpSettings, PickWiring};
use crate::camera::{act_out_pick, Camera, CameraError, CameraState, Frame};
use crate::config::{CaptureConfig, Config, ServerConfig};
use crate::parts::Part;

/// How often sleeping loops re-check the stop flag.
pub const STOP_POLL: Duration = Duration::from_millis(50);
/// Pause after a camera error before the next frame request (no busy loop on a bad device).
pub const ERROR_BACKOFF: Duration = Duration::from_millis(100);

/// Pick commands that may wait for the camera thread; more are refused as busy (the API
/// lets one pick through at a time, so one slot is enough).
pub const CAMERA_COMMAND_QUEUE: usize = 1;

/// A command not taken yet.
const PENDING: u8 = 0;
/// Taken by the camera thread: it will be acted out and answered.
const STARTED: u8 = 1;
/// Withdrawn by the requester before the camera thread took it.
const WITHDRAWN: u8 = 2;

/// A request to the camera thread, answered on `reply`.
#[derive(Debug)]
pub struct CameraCommand {
    /// The pick to act out.
    pub pick: CameraPick,
    /// Who has the command: pending, taken by the camera thread, or withdrawn.
    claim: Arc<AtomicU8>,
    /// Where the result goes.
    pub reply: SyncSender<Result<PickCapture, CameraControlError>>,
}

impl CameraCommand {
    /// A command for `pick`, answered on `reply`.
    pub fn new(
        pick: CameraPick,
        reply: SyncSender<Result<PickCapture, CameraControlError>>,
    ) -> Self {
        Self { pick, claim: Arc::new(AtomicU8::new(PENDING)), reply }
    }

    /// The camera thread takes the command; `false` when the requester withdrew it (then it
    /// must not be acted out).
    pub fn start(&self) -> bool {
        self.claim.compare_exchange(PENDING, STARTED, Ordering::AcqRel, Ordering::Acquire).is_ok()
    }
}

/// The requester withdraws a command; `false` when the camera thread already took it (then
/// its result must be awaited).
fn withdraw(claim: &AtomicU8) -> bool {
    claim.compare_exchange(PENDING, WITHDRAWN, Ordering::AcqRel, Ordering::Acquire).is_ok()
}

/// [`CameraControl`] over the camera thread's command channel.
#[derive(Debug)]
pub struct CameraCommands {
    tx: SyncSender<CameraCommand>,
    accept_wait: Duration,
}

impl CameraCommands {
    /// A channel to the camera thread (its receiving end goes to [`capture_loop`]); a
    /// requester waits `accept_wait` for the thread to take a pick.
    pub fn channel(accept_wait: Duration) -> (Self, Receiver<CameraCommand>) {
        let (tx, rx) = mpsc::sync_channel(CAMERA_COMMAND_QUEUE);
        (Self { tx, accept_wait }, rx)
    }
}

impl CameraControl for CameraCommands {
    fn pick_and_capture(&self, pick: CameraPick) -> Result<PickCapture, CameraControlError> {
        let (reply, rx) = mpsc::sync_channel(1);
        let cmd = CameraCommand::new(pick, reply);
        let claim = cmd.claim.clone();
        self.tx.try_send(cmd).map_err(|e| match e {
            TrySendError::Full(_) => CameraControlError::Busy,
            TrySendError::Disconnected(_) => {
                CameraControlError::Unavailable("the camera thread stopped".into())
            }
        })?;
        let stopped = || CameraControlError::Unavailable("the camera thread stopped".into());
        match rx.recv_timeout(self.accept_wait) {
            Ok(result) => result,
            Err(mpsc::RecvTimeoutError::Disconnected) => Err(stopped()),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if withdraw(&claim) {
                    return Err(CameraControlError::NotTaken);
                }
                // Taken: the camera thread bounds the pick and its frame wait; the result
                // must be recorded, so wait for it.
                rx.recv().map_err(|_| stopped())?
            }
        }
    }
}

/// Acts out one command on the camera thread: the pick, then the first frame after it
/// (also queued for the live view), waiting at most `wait` for it. A withdrawn command is
/// dropped untouched.
pub fn run_command(
    camera: &mut dyn Camera,
    cmd: CameraCommand,
    queue: &FrameQueue,
    live: &LiveView,
    wait: Duration,
) {
    if !cmd.start() {
        tracing::debug!("a pick was withdrawn before the camera took it");
        return;
    }
    let mut act = || -> Result<PickCapture, CameraControlError> {
        let outcome = match cmd.pick.request {
            Some(request) => match act_out_pick(camera, &request) {
                Ok(o) => Some(o),
                Err(CameraError::Unsupported(_)) if cmd.pick.observe_if_unsupported => None,
                Err(e) => return Err(e.into()),
            },
            None => None,
        };
        // From here on the pick happened: a missing frame is no error, it is recorded.
        let deadline = Instant::now() + wait;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(PickCapture { outcome, frame: None });
            }
            match camera.next_frame(left) {
                Ok(Some(frame)) => {
                    if queue.push(frame.clone()) {
                        live.add_dropped(1);
                    }
                    return Ok(PickCapture { outcome, frame: Some(frame) });
                }
                Ok(None) => {}
                Err(e) => {
                    live.add_error();
                    tracing::warn!("no frame after a pick: {}", ErrorChain(&e));
                    return Ok(PickCapture { outcome, frame: None });
                }
            }
        }
    };
    let result = act();
    // The requester waits for a taken command; it is gone only if the server is stopping.
    if cmd.reply.send(result).is_err() {
        tracing::error!("a pick was acted out while the server stopped: not recorded");
    }
}

/// Errors of the daemon.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The listen address could not be bound.
    #[error("cannot listen on {addr} ({origin})")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Where the address comes from (the config key, or the local default).
        origin: &'static str,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The HTTP server failed.
    #[error("HTTP server failed")]
    Serve(#[source] std::io::Error),
    /// A worker thread could not be started or panicked.
    #[error("{thread} thread: {problem}")]
    Thread {
        /// Which thread.
        thread: &'static str,
        /// What happened.
        problem: String,
    },
}

/// Bounded frame queue: pushing into a full queue drops the oldest frame.
#[derive(Debug)]
pub struct FrameQueue {
    inner: Mutex<(VecDeque<Frame>, bool)>,
    ready: Condvar,
    capacity: usize,
}

impl FrameQueue {
    /// A queue of `capacity` frames (at least 1).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            inner: Mutex::new((VecDeque::with_capacity(capacity), false)),
            ready: Condvar::new(),
            capacity,
        }
    }

    fn lock(&self) -> MutexGuard<'_, (VecDeque<Frame>, bool)> {
        // Poisoning only means a panic elsewhere; the deque is still valid.
        self.inner.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Appends `frame`; returns `true` when the oldest frame was dropped to make room.
    pub fn push(&self, frame: Frame) -> bool {
        let mut g = self.lock();
        let dropped = g.0.len() >= self.capacity;
        if dropped {
            g.0.pop_front();
        }
        g.0.push_back(frame);
        self.ready.notify_one();
        dropped
    }

    /// Takes the oldest frame, waiting up to `timeout`; `None` on timeout or once closed.
    pub fn pop(&self, timeout: Duration) -> Option<Frame> {
        let deadline = Instant::now() + timeout;
        let mut g = self.lock();
        loop {
            if let Some(f) = g.0.pop_front() {
                return Some(f);
            }
            let now = Instant::now();
            if g.1 || now >= deadline {
                return None;
            }
            g = match self.ready.wait_timeout(g, deadline - now) {
                Ok((g, _)) => g,
                Err(p) => p.into_inner().0,
            };
        }
    }

    /// Wakes waiting consumers for good.
    pub fn close(&self) {
        self.lock().1 = true;
        self.ready.notify_all();
    }

    /// Frames waiting.
    pub fn len(&self) -> usize {
        self.lock().0.len()
    }

    /// Whether no frame is waiting.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

fn sleep_unless_stopped(stop: &AtomicBool, total: Duration) {
    let end = Instant::now() + total;
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if now >= end {
            return;
        }
        std::thread::sleep(STOP_POLL.min(end - now));
    }
}

/// The camera thread: open (retrying while the device is missing), start, then push
/// frames into `queue` until `stop`, acting out `commands` between frames; then stop the
/// camera.
pub fn capture_loop(
    mut camera: Box<dyn Camera>,
    commands: &Receiver<CameraCommand>,
    queue: &FrameQueue,
    live: &LiveView,
    stop: &AtomicBool,
    cfg: &CaptureConfig,
    pick_wait: Duration,
) {
    while !stop.load(Ordering::Relaxed) && camera.state() != CameraState::Streaming {
        let step = match camera.state() {
            CameraState::Opened => camera.start(),
            _ => camera.open().and_then(|()| camera.start()),
        };
        live.set_state(camera.state());
        if let Err(e) = step {
            live.add_error();
            tracing::warn!(
                "camera not ready ({}); retrying in {:?}",
                ErrorChain(&e),
                cfg.camera_retry
            );
            sleep_unless_stopped(stop, cfg.camera_retry);
        }
    }
    if let Ok(info) = camera.device_info() {
        tracing::info!(
            "camera {} (serial {}, firmware {:?}) at {}",
            info.name,
            info.serial,
            info.firmware,
            info.location
        );
        live.set_device(format!("{} (serial {})", info.name, info.serial));
    }
    let mut last_state = camera.state();
    while !stop.load(Ordering::Relaxed) {
        while let Ok(cmd) = commands.try_recv() {
            run_command(camera.as_mut(), cmd, queue, live, pick_wait);
        }
        match camera.next_frame(cfg.frame_timeout) {
            Ok(Some(frame)) => {
                tracing::trace!(frame = frame.frame_counter, "frame");
                if queue.push(frame) {
                    tracing::trace!("frame queue full: dropped the oldest frame");
                    live.add_dropped(1);
                }
            }
            Ok(None) => tracing::trace!("no frame within {:?}", cfg.frame_timeout),
            Err(e) => {
                live.add_error();
                if matches!(e, CameraError::Disconnected { .. }) {
                    tracing::warn!("{}; reconnecting", ErrorChain(&e));
                } else {
                    tracing::trace!("frame failed: {}", ErrorChain(&e));
                }
                sleep_unless_stopped(stop, ERROR_BACKOFF);
            }
        }
        let state = camera.state();
        if state != last_state {
            tracing::info!("camera {last_state:?} -> {state:?}");
            last_state = state;
        }
        live.set_state(state);
    }
    if let Err(e) = camera.stop() {
        tracing::warn!("stopping the camera: {}", ErrorChain(&e));
    }
    live.set_state(camera.state());
}

/// The pipeline thread: moves frames from the queue to the live view.
pub fn pipeline_loop(queue: &FrameQueue, live: &LiveView, stop: &AtomicBool) {
    while !stop.load(Ordering::Relaxed) {
        if let Some(frame) = queue.pop(STOP_POLL) {
            live.publish(frame, Instant::now());
        }
    }
}

/// Sends one `sd_notify` datagram (`READY=1`, `WATCHDOG=1`, ...) to the socket at `path`
/// (a leading `@` names a Linux abstract socket).
///
/// # Errors
/// Socket creation or send failure.
pub fn notify_socket(path: &OsStr, message: &str) -> std::io::Result<()> {
    let sock = UnixDatagram::unbound()?;
    let bytes = path.as_encoded_bytes();
    if let Some(name) = bytes.strip_prefix(b"@") {
        #[cfg(target_os = "linux")]
        {
            use std::os::linux::net::SocketAddrExt;
            let addr = std::os::unix::net::SocketAddr::from_abstract_name(name)?;
            sock.send_to_addr(message.as_bytes(), &addr)?;
            return Ok(());
        }
        #[cfg(not(target_os = "linux"))]
        {
            let _ = name;
            return Err(std::io::Error::other("abstract sockets need Linux"));
        }
    }
    sock.send_to(message.as_bytes(), std::path::Path::new(path))?;
    Ok(())
}

/// Notifies systemd when `NOTIFY_SOCKET` is set; failures are logged, not fatal.
pub fn notify_systemd(message: &str) {
    if let Some(path) = std::env::var_os("NOTIFY_SOCKET") {
        if let Err(e) = notify_socket(&path, message) {
            tracing::warn!("sd_notify {message:?}: {e}");
        }
    }
}

/// The watchdog ping interval systemd asks for (`WATCHDOG_USEC / 2`), if any.
pub fn watchdog_interval() -> Option<Duration> {
    let usec: u64 = std::env::var("WATCHDOG_USEC").ok()?.parse().ok()?;
    if let Ok(pid) = std::env::var("WATCHDOG_PID") {
        if pid.parse::<u32>().ok() != Some(std::process::id()) {
            return None;
        }
    }
    (usec > 0).then(|| Duration::from_micros(usec / 2))
}

/// Resolves on SIGTERM (systemd stop) or ctrl-c.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
}

/// Where a configured listen address comes from, for the bind error.
pub const LISTEN_CONFIG_KEY: &str = "config key server.listen";

/// Binds the listen address for [`serve`]; `origin` names where it comes from (e.g.
/// [`LISTEN_CONFIG_KEY`]) so a port in use says what to change.
///
/// # Errors
/// [`DaemonError::Bind`].
pub async fn bind(addr: SocketAddr, origin: &'static str) -> Result<TcpListener, DaemonError> {
    TcpListener::bind(addr).await.map_err(|source| DaemonError::Bind { addr, origin, source })
}

/// The accept loop's limits from the `[server]` config.
pub fn listen_limits(c: &ServerConfig) -> ListenLimits {
    ListenLimits {
        max_connections: c.max_connections,
        max_connections_per_client: c.max_connections_per_client,
        conn: ConnLimits {
            header_read_timeout: c.header_read_timeout,
            idle_timeout: c.idle_timeout,
            max_head_bytes: c.max_request_head_bytes,
            max_headers: c.max_request_headers,
            max_uri_bytes: c.max_uri_bytes,
        },
    }
}

fn spawn(
    name: &'static str,
    f: impl FnOnce() + Send + 'static,
) -> Result<JoinHandle<()>, DaemonError> {
    std::thread::Builder::new()
        .name(format!("glint-{name}"))
        .spawn(f)
        .map_err(|e| DaemonError::Thread { thread: name, problem: e.to_string() })
}

async fn join(name: &'static str, handle: JoinHandle<()>) -> Result<(), DaemonError> {
    let joined = tokio::task::spawn_blocking(move || handle.join()).await;
    match joined {
        Ok(Ok(())) => Ok(()),
        _ => Err(DaemonError::Thread { thread: name, problem: "panicked".into() }),
    }
}

/// Runs the daemon on a bound listener ([`bind`]) until `shutdown` resolves.
///
/// # Errors
/// [`DaemonError::Serve`] if the HTTP server fails, [`DaemonError::Thread`] if a worker
/// thread cannot start or panicked.
pub async fn serve<F>(
    listener: TcpListener,
    config: &Config,
    camera: Box<dyn Camera>,
    repo: Arc<dyn SceneRepository>,
    shutdown: F,
) -> Result<(), DaemonError>
where
    F: Future<Output = ()> + Send + 'static,
{
    serve_with_parts(listener, config, camera, Vec::new(), repo, shutdown).await
}

/// [`serve`] with the parts the camera sees: with `[reason] enabled` and at least one part,
/// a reasoning worker thread prepares their templates and poses every stored scene.
///
/// # Errors
/// As [`serve`].
pub async fn serve_with_parts<F>(
    listener: TcpListener,
    config: &Config,
    camera: Box<dyn Camera>,
    parts: Vec<Part>,
    repo: Arc<dyn SceneRepository>,
    shutdown: F,
) -> Result<(), DaemonError>
where
    F: Future<Output = ()> + Send + 'static,
{
    let live = Arc::new(LiveView::new());
    let stop = Arc::new(AtomicBool::new(false));
    let queue = Arc::new(FrameQueue::new(config.capture.frame_queue));

    let (commands, command_rx) = CameraCommands::channel(config.pick.frame_timeout);
    let camera_thread = {
        let (queue, live, stop, cfg) =
            (queue.clone(), live.clone(), stop.clone(), config.capture.clone());
        let wait = config.pick.frame_timeout;
        spawn("camera", move || {
            capture_loop(camera, &command_rx, &queue, &live, &stop, &cfg, wait);
        })?
    };
    let pipeline_thread = {
        let (queue, live, stop) = (queue.clone(), live.clone(), stop.clone());
        spawn("pipeline", move || pipeline_loop(&queue, &live, &stop))?
    };

    let reasoner = (config.reason.enabled && !parts.is_empty())
        .then(|| Arc::new(Reasoner::new(config.reason.queue, parts.len())));
    let slot = live.clone();
    let trigger = ReasoningCapture::new(
        move || slot.latest().map(|f| (*f).clone()),
        repo.clone(),
        reasoner.clone(),
    );
    let state = AppState::new(
        HttpSettings::from(&config.server),
        repo.clone(),
        Arc::new(trigger),
        live.clone(),
    );
    state.set_picks(PickWiring { config: config.pick.clone(), camera: Arc::new(commands) });
    let reasoner_thread = match &reasoner {
        Some(r) => {
            state.set_reasoner(r.clone());
            let (r, stop, cfg, events) =
                (r.clone(), stop.clone(), config.reason.clone(), state.clone());
            Some(spawn("reasoner", move || {
                r.run(&parts, &cfg, repo.as_ref(), &|e| events.publish(e), &stop);
            })?)
        }
        None => None,
    };

    let addr = listener.local_addr().map_err(DaemonError::Serve)?;
    let (drain_tx, drain_rx) = tokio::sync::watch::channel(false);
    let server = listen::serve(
        listener,
        app(state.clone()),
        listen_limits(&config.server),
        state.http_metrics().clone(),
        drain_rx,
    );
    let mut server = tokio::spawn(server);
    notify_systemd("READY=1");
    tracing::info!("serving http://{addr} (dashboard at /)");
    let watchdog = watchdog_interval().map(|every| {
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(every);
            loop {
                tick.tick().await;
                notify_systemd("WATCHDOG=1");
            }
        })
    });

    let mut result = tokio::select! {
        r = &mut server => Some(r),
        () = shutdown => None,
    };
    notify_systemd("STOPPING=1");
    tracing::info!("stopping: draining requests for up to {:?}", config.server.drain_timeout);
    state.begin_shutdown();
    drain_tx.send_replace(true);
    if result.is_none() {
        match tokio::time::timeout(config.server.drain_timeout, &mut server).await {
            Ok(r) => result = Some(r),
            Err(_) => {
                tracing::warn!(
                    "connections still open after {:?}; closing them",
                    config.server.drain_timeout
                );
                server.abort();
            }
        }
    }
    if let Some(w) = watchdog {
        w.abort();
    }
    stop.store(true, Ordering::Relaxed);
    queue.close();
    join("camera", camera_thread).await?;
    join("pipeline", pipeline_thread).await?;
    if let (Some(r), Some(handle)) = (&reasoner, reasoner_thread) {
        r.close();
        // A scene under way (or a template build) may take a while: bounded, then detached
        // (polled, so no blocking task holds the runtime's shutdown up).
        let until = Instant::now() + config.server.drain_timeout;
        while !handle.is_finished() && Instant::now() < until {
            tokio::time::sleep(STOP_POLL).await;
        }
        if handle.is_finished() {
            join("reasoner", handle).await?;
        } else {
            tracing::warn!(
                "the reasoning worker is still busy after {:?}; leaving it",
                config.server.drain_timeout
            );
        }
    }
    tracing::info!("stopped");
    match result {
        Some(Ok(())) | None => Ok(()),
        Some(Err(e)) => Err(DaemonError::Thread { thread: "http", problem: e.to_string() }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn queue_drops_oldest_when_full() {
        let q = FrameQueue::new(2);
        let mut f = crate::server::images::tests::frame(2, 2);
        let mut dropped = 0;
        for i in 0..5 {
            f.frame_counter = i;
            dropped += usize::from(q.push(f.clone()));
        }
        assert_eq!(dropped, 3);
        assert_eq!(q.pop(Duration::ZERO).map(|f| f.frame_counter), Some(3));
        assert_eq!(q.pop(Duration::ZERO).map(|f| f.frame_counter), Some(4));
        assert!(q.pop(Duration::from_millis(1)).is_none());
        q.close();
        assert!(q.pop(Duration::from_secs(5)).is_none());
    }

    #[test]
    fn notify_reaches_a_datagram_socket() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let server = UnixDatagram::bind(&path).unwrap();
        notify_socket(path.as_os_str(), "READY=1").unwrap();
        let mut buf = [0u8; 64];
        let n = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"READY=1");
    }
}
