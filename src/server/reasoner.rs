//! The daemon's reasoning worker (issue 15 item 2): every stored scene goes to one worker
//! thread (a plain OS thread, never the async runtime) that runs MoPR ([`crate::mopr`]) on
//! the in-memory frame and writes the typed [`PoseResults`] into the scene's results slot
//! (one store write: it appears whole or not at all), then announces SSE `poses_ready`.
//!
//! ```text
//! capture / pick ──► ReasonQueue (1–2 scenes; full: the OLDEST waiting scene is dropped)
//!     ──► worker thread: templates (once, at start) ──► masks ──► MoPR ──► results slot ──► SSE
//! ```
//!
//! Queue policy: submitting never blocks the capture path. When the queue is full the
//! oldest waiting scene is dropped (counted in `/status` `reasoning.dropped`): a robot asks
//! about the newest scene, and an old one would only delay it. A dropped scene keeps an
//! empty results slot (`next-pick` on it answers 409 `no_pose_results`).
//!
//! Templates of the camera's part are loaded from (or built into) the template cache at
//! start-up on the worker thread; `/status` shows the progress, and scenes queued meanwhile
//! wait. A scene captured right after a pick is reasoned incrementally from the previous
//! one's result (DESIGN §5.5, `[reason] incremental`). Each frame's instance masks come from
//! [`super::segmenting`] first: the camera's own, or the learned (or classical) segmenter.
//! MoPR runs in the worker's own rayon pool at a lower CPU priority
//! ([`super::priority`]): pose queries and captures are answered first, reasoning gets the
//! rest.
//! Pick feedback: a failed grasp marks the pose near it doubtful in the next results
//! ([`Reasoner::doubt`]), so the next-pick policy does not offer it again.

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

use nalgebra::{Point3, Vector3};
use serde::Serialize;

use super::error::ErrorChain;
use super::priority::{lower_reasoning_thread, ReasoningPriority};
use super::reasoning_metrics::ReasoningMetrics;
use super::repo::SceneSummary;
use super::repo::{captured_scene, CaptureError, CaptureRequest, CaptureTrigger, SceneRepository};
use super::segmenting::{RecentMasks, Segmenter, SegmentingError};
use super::SceneEvent;
use crate::camera::Frame;
use crate::config::ReasonConfig;
use crate::geometry::model::{ModelParams, ObjectModel};
use crate::linemod::templates::TemplateSet;
use crate::metric::vote::{vote, VoteFrame, VoteParams, VotePart};
use crate::metric::MetricModel;
use crate::mopr::{
    self, reason_incremental, IncrementalParams, MoprFrame, PartModel, PartParams, PreviousFrame,
};
use crate::parts::grasp::grasp_points;
use crate::parts::Part;
use crate::picking::{PartGeometry, PartLibrary};
use crate::render::RenderMesh;
use crate::results::{PoseResults, ReasoningMode};
use crate::store::{now_unix_ms, SceneId};

/// How often the idle worker re-checks the stop flag.
pub const WORKER_POLL: Duration = Duration::from_millis(50);
/// A failed grasp marks a pose doubtful when its origin is this close to the failed
/// instance's position, metres.
pub const DOUBT_RADIUS_M: f64 = 0.02;

/// Errors of the reasoning worker (each is logged once by the worker and counted).
#[derive(Debug, thiserror::Error)]
pub enum ReasonerError {
    /// A part's model or templates could not be prepared.
    #[error("preparing part {part} for reasoning")]
    Part {
        /// The part's name.
        part: String,
        /// The cause.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The frame cannot be reasoned about.
    #[error("scene {scene}: {problem}")]
    Frame {
        /// The scene.
        scene: SceneId,
        /// What is missing.
        problem: String,
    },
    /// MoPR failed.
    #[error("scene {scene}: MoPR failed")]
    Mopr {
        /// The scene.
        scene: SceneId,
        /// The cause.
        #[source]
        source: mopr::MoprError,
    },
    /// The configured perceptual metric could not be loaded (reasoning stays off: a metric
    /// that was asked for is never silently skipped).
    #[error("loading the perceptual metric {}", model.display())]
    Metric {
        /// The model file.
        model: std::path::PathBuf,
        /// The cause.
        #[source]
        source: crate::metric::MetricModelError,
    },
    /// Voting among MoPR's candidates failed.
    #[error("scene {scene}: perceptual metric vote failed")]
    Vote {
        /// The scene.
        scene: SceneId,
        /// The cause.
        #[source]
        source: crate::metric::vote::VoteError,
    },
    /// The frame's instance masks could not be made.
    #[error("scene {scene}: instance masks")]
    Masks {
        /// The scene.
        scene: SceneId,
        /// The cause.
        #[source]
        source: SegmentingError,
    },
    /// `[reason] masks = "model"` and the model cannot be loaded (reasoning stays off).
    #[error("[reason] masks = \"model\"")]
    Segmenter(#[source] SegmentingError),
    /// The results could not be stored.
    #[error("scene {scene}: storing the results")]
    Store {
        /// The scene.
        scene: SceneId,
        /// The cause.
        #[source]
        source: super::RepoError,
    },
}

/// The last reasoned scene, which the next one after a pick starts from.
struct Reasoned {
    intrinsics: crate::geometry::Intrinsics,
    depth_m: Vec<f32>,
    masks: Arc<Vec<crate::geometry::InstanceId>>,
    output: mopr::MoprOutput,
}

/// What every job of the worker reads.
#[derive(Clone, Copy)]
struct JobContext<'a> {
    parts: &'a [&'a PartModel],
    metric: Option<&'a MetricModel>,
    cfg: &'a ReasonConfig,
    repo: &'a dyn SceneRepository,
    publish: &'a (dyn Fn(SceneEvent) + Sync),
}

/// One scene for the worker.
#[derive(Debug, Clone)]
pub struct ReasonJob {
    /// The stored scene.
    pub scene_id: SceneId,
    /// Its frame, as captured (with the camera's instance masks).
    pub frame: Frame,
    /// Captured right after a pick: incremental MoPR starts from the previous result.
    pub after_pick: bool,
}

/// Bounded queue of waiting scenes; a push into a full queue drops the oldest.
#[derive(Debug)]
struct ReasonQueue {
    inner: Mutex<(VecDeque<ReasonJob>, bool)>,
    ready: Condvar,
    capacity: usize,
}

impl ReasonQueue {
    fn new(capacity: usize) -> Self {
        Self {
            inner: Mutex::new((VecDeque::new(), false)),
            ready: Condvar::new(),
            capacity: capacity.max(1),
        }
    }

    fn lock(&self) -> MutexGuard<'_, (VecDeque<ReasonJob>, bool)> {
        self.inner.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Appends `job`; returns the scene dropped to make room.
    fn push(&self, job: ReasonJob) -> Option<SceneId> {
        let mut g = self.lock();
        let dropped = (g.0.len() >= self.capacity).then(|| g.0.pop_front()).flatten();
        g.0.push_back(job);
        self.ready.notify_one();
        dropped.map(|j| j.scene_id)
    }

    fn pop(&self, timeout: Duration) -> Option<ReasonJob> {
        let mut g = self.lock();
        if g.0.is_empty() && !g.1 {
            g = match self.ready.wait_timeout(g, timeout) {
                Ok((g, _)) => g,
                Err(p) => p.into_inner().0,
            };
        }
        g.0.pop_front()
    }

    fn len(&self) -> usize {
        self.lock().0.len()
    }

    fn close(&self) {
        self.lock().1 = true;
        self.ready.notify_all();
    }
}

/// State of the templates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TemplatesState {
    /// Being loaded or built.
    Preparing,
    /// Ready: scenes are reasoned.
    Ready,
    /// Failed (the reason is in the log and in `error`): scenes are not reasoned.
    Failed,
}

/// `/status` → `reasoning`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReasoningStatus {
    /// Templates of the camera's part(s).
    pub templates: TemplatesState,
    /// Parts whose templates are ready, of `parts_total`.
    pub parts_ready: usize,
    /// Parts to prepare.
    pub parts_total: usize,
    /// Why preparing failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Stage in progress: `templates`, `reasoning`, `storing`, or `null` when idle.
    pub stage: Option<&'static str>,
    /// Scene being reasoned about.
    pub scene_in_progress: Option<SceneId>,
    /// How the last scene was reasoned (`full` before any): `incremental` after a pick when
    /// `[reason] incremental` is on, `incremental_fallback` when its change detection was
    /// unsure (DESIGN §5.5).
    pub mode: ReasoningMode,
    /// Scenes waiting.
    pub queued: usize,
    /// Scenes dropped from a full queue.
    pub dropped: u64,
    /// Scenes reasoned.
    pub reasoned: u64,
    /// Scenes that failed (frame without masks, MoPR or store errors).
    pub failed: u64,
    /// The last reasoned scene.
    pub last_scene_id: Option<SceneId>,
    /// Its wall time, seconds.
    pub last_seconds: Option<f64>,
    /// When it finished, ms since the Unix epoch.
    pub last_finished_unix_ms: Option<u64>,
    /// Where the last scene's instance masks came from (`[reason] masks`).
    pub masks: Option<super::segmenting::MaskOrigin>,
}

/// Render meshes of the prepared parts by BOP object id (the dashboard's pose overlays).
pub type PartMeshes = BTreeMap<u32, RenderMesh>;

/// The worker's shared side: queue, status, part library, meshes, metrics, doubts.
pub struct Reasoner {
    queue: ReasonQueue,
    status: Mutex<ReasoningStatus>,
    library: OnceLock<Arc<PartLibrary>>,
    meshes: OnceLock<Arc<PartMeshes>>,
    metrics: ReasoningMetrics,
    /// Camera-frame positions of failed grasps not yet applied to a result.
    doubts: Mutex<Vec<[f64; 3]>>,
    /// The masks of the last reasoned scenes (the dashboard's mask layer).
    recent_masks: RecentMasks,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Reasoner {
    /// A reasoner with a queue of `queue` scenes for `parts` parts.
    pub fn new(queue: usize, parts: usize) -> Self {
        Self {
            queue: ReasonQueue::new(queue),
            status: Mutex::new(ReasoningStatus {
                templates: TemplatesState::Preparing,
                parts_ready: 0,
                parts_total: parts,
                error: None,
                stage: Some("templates"),
                scene_in_progress: None,
                mode: ReasoningMode::Full,
                queued: 0,
                dropped: 0,
                reasoned: 0,
                failed: 0,
                last_scene_id: None,
                last_seconds: None,
                last_finished_unix_ms: None,
                masks: None,
            }),
            library: OnceLock::new(),
            meshes: OnceLock::new(),
            metrics: ReasoningMetrics::default(),
            doubts: Mutex::new(Vec::new()),
            recent_masks: RecentMasks::default(),
        }
    }

    /// The instance masks scene `id` was reasoned with, while still kept in memory (the
    /// last [`super::segmenting::RECENT_MASKS`] scenes).
    pub fn masks(
        &self,
        id: SceneId,
    ) -> Option<(super::segmenting::MaskOrigin, Arc<Vec<crate::geometry::InstanceId>>)> {
        self.recent_masks.get(id)
    }

    /// Queues a stored scene; never blocks (a full queue drops the oldest waiting scene).
    pub fn submit(&self, scene_id: SceneId, frame: Frame, after_pick: bool) {
        if let Some(old) = self.queue.push(ReasonJob { scene_id, frame, after_pick }) {
            tracing::info!("reasoning queue full: scene {old} dropped for scene {scene_id}");
            lock(&self.status).dropped += 1;
        }
    }

    /// The status, with the queue length.
    pub fn status(&self) -> ReasoningStatus {
        let mut s = lock(&self.status).clone();
        s.queued = self.queue.len();
        s
    }

    /// Grasps and voxels of the prepared parts (empty until the templates are ready); shared,
    /// not copied, per request.
    pub fn library(&self) -> Arc<PartLibrary> {
        self.library.get().cloned().unwrap_or_default()
    }

    /// Render meshes of the prepared parts (empty until the templates are ready).
    pub fn meshes(&self) -> Arc<PartMeshes> {
        self.meshes.get().cloned().unwrap_or_default()
    }

    /// The Prometheus text of the reasoning histograms.
    pub fn metrics_text(&self) -> String {
        self.metrics.render()
    }

    /// A grasp failed on the part at `cam_t_obj_m` (camera frame): the pose there is doubtful
    /// in the next result.
    pub fn doubt(&self, cam_t_obj_m: [f64; 3]) {
        lock(&self.doubts).push(cam_t_obj_m);
    }

    /// Stops the worker once the current scene is done.
    pub fn close(&self) {
        self.queue.close();
    }

    fn set_stage(&self, stage: Option<&'static str>, scene: Option<SceneId>) {
        let mut s = lock(&self.status);
        s.stage = stage;
        s.scene_in_progress = scene;
    }

    fn fail(&self, e: &ReasonerError) {
        tracing::warn!("reasoning: {}", ErrorChain(e));
        lock(&self.status).failed += 1;
    }

    /// Prepares the parts (models, templates from the cache or built, grasps, voxels).
    fn prepare(&self, parts: &[Part], cfg: &ReasonConfig) -> Result<Vec<PartModel>, ReasonerError> {
        let mp = ModelParams::default();
        let mut models = Vec::new();
        let mut library = PartLibrary::new();
        let mut meshes = PartMeshes::new();
        for part in parts {
            let err = |source: Box<dyn std::error::Error + Send + Sync>| ReasonerError::Part {
                part: part.name.to_string(),
                source,
            };
            let symmetries =
                part.symmetry_set(mp.continuous_symmetry_step_rad).map_err(|e| err(e.into()))?;
            let model = ObjectModel::new(part.obj_id, part.mesh.clone(), symmetries, &mp)
                .map_err(|e| err(e.into()))?;
            let started = Instant::now();
            let templates =
                TemplateSet::load_or_build(&part.mesh, &cfg.templates, &cfg.template_cache_dir)
                    .map_err(|e| err(e.into()))?;
            tracing::info!(
                "templates of {} ready in {:.1} s (cache {})",
                part.name,
                started.elapsed().as_secs_f64(),
                cfg.template_cache_dir.display()
            );
            let v = &model.voxels;
            let voxels = (0..v.occupied.len())
                .filter(|&i| v.occupied[i])
                .map(|i| {
                    let (yz, k) = (i / v.dims[2], i % v.dims[2]);
                    let (x, y) = (yz / v.dims[1], yz % v.dims[1]);
                    v.origin_m + Vector3::new(x as f64, y as f64, k as f64) * v.pitch_m
                })
                .collect::<Vec<Point3<f64>>>();
            library.insert(
                part.obj_id,
                PartGeometry { obj_t_grasps: grasp_points(part), voxels_obj_m: voxels },
            );
            let prepared = PartModel::new(model, templates, &PartParams::default())
                .map_err(|e| err(e.into()))?;
            meshes.insert(part.obj_id, prepared.mesh.clone());
            models.push(prepared);
            lock(&self.status).parts_ready += 1;
        }
        let _ = self.library.set(Arc::new(library));
        let _ = self.meshes.set(Arc::new(meshes));
        Ok(models)
    }

    /// The worker thread: prepares the parts, then reasons about queued scenes until
    /// `stop` (or [`Reasoner::close`]).
    pub fn run(
        &self,
        parts: &[Part],
        cfg: &ReasonConfig,
        repo: &dyn SceneRepository,
        publish: &(dyn Fn(SceneEvent) + Sync),
        stop: &AtomicBool,
    ) {
        // The learned models first: a configured model that cannot be loaded fails at once,
        // before the (slow) templates are built.
        let mut segmenter = Segmenter::new(&cfg.segment);
        if segmenter.always_model() {
            if let Err(source) = segmenter.model() {
                self.disable(&ReasonerError::Segmenter(source));
                return;
            }
        }
        let prepared = cfg
            .metric
            .as_ref()
            .map(|mc| {
                MetricModel::load(&mc.model, &mc.runtime)
                    .map_err(|source| ReasonerError::Metric { model: mc.model.clone(), source })
            })
            .transpose()
            .and_then(|metric| Ok((self.prepare(parts, cfg)?, metric)));
        let (models, metric) = match prepared {
            Ok(prepared) => {
                let mut s = lock(&self.status);
                s.templates = TemplatesState::Ready;
                s.stage = None;
                prepared
            }
            Err(e) => {
                self.disable(&e);
                return;
            }
        };
        let refs: Vec<&PartModel> = models.iter().collect();
        let pool = reasoning_pool(cfg.priority);
        let mut previous: Option<Reasoned> = None;
        while !stop.load(Ordering::Relaxed) {
            let Some(job) = self.queue.pop(WORKER_POLL) else {
                continue;
            };
            let mut run = || {
                let ctx = JobContext { parts: &refs, metric: metric.as_ref(), cfg, repo, publish };
                self.reason_one(&job, &ctx, &mut segmenter, &mut previous)
            };
            let done = match &pool {
                Some(pool) => pool.install(run),
                None => run(),
            };
            if let Err(e) = done {
                self.fail(&e);
            }
            self.set_stage(None, None);
        }
    }

    /// Reasoning stays off for good: logged once, the error in `/status`.
    fn disable(&self, e: &ReasonerError) {
        tracing::error!("reasoning disabled: {}", ErrorChain(e));
        let mut s = lock(&self.status);
        s.templates = TemplatesState::Failed;
        s.error = Some(ErrorChain(e).to_string());
        s.stage = None;
    }

    fn reason_one(
        &self,
        job: &ReasonJob,
        ctx: &JobContext<'_>,
        segmenter: &mut Segmenter,
        previous: &mut Option<Reasoned>,
    ) -> Result<(), ReasonerError> {
        let JobContext { parts, metric, cfg, repo, publish } = *ctx;
        let scene = job.scene_id;
        self.set_stage(Some("reasoning"), Some(scene));
        let f = &job.frame;
        let k = f.color_intrinsics.pinhole;
        let bad = |problem: &str| ReasonerError::Frame { scene, problem: problem.to_string() };
        let depth = match &f.depth_aligned_to_color {
            Some(d) => d,
            None if f.depth_intrinsics.pinhole.width == k.width
                && f.depth_intrinsics.pinhole.height == k.height =>
            {
                &f.depth_m
            }
            None => return Err(bad("depth is not registered to the colour image")),
        };
        self.set_stage(Some("segmenting"), Some(scene));
        let (masks, origin) =
            segmenter.masks(f, depth).map_err(|source| ReasonerError::Masks { scene, source })?;
        self.recent_masks.insert(scene, origin, Arc::clone(&masks));
        self.set_stage(Some("reasoning"), Some(scene));
        let frame = MoprFrame { intrinsics: k, rgb: &f.rgb, depth_m: depth, masks: &masks };
        let started = Instant::now();
        // After a pick, from the previous scene's result (DESIGN §5.5); the previous result is
        // dropped first, so a failure never leaves a stale one to start from.
        let before = previous.take().filter(|_| job.after_pick && cfg.incremental);
        let mut out = match &before {
            Some(p) => {
                let pf = PreviousFrame {
                    intrinsics: p.intrinsics,
                    depth_m: &p.depth_m,
                    masks: &p.masks,
                    output: &p.output,
                };
                reason_incremental(&pf, &frame, parts, &cfg.mopr, &IncrementalParams::default())
                    .map(|o| o.output)
            }
            None => mopr::reason(&frame, parts, &cfg.mopr),
        }
        .map_err(|source| ReasonerError::Mopr { scene, source })?;
        drop(before);
        if let Some(model) = metric {
            self.set_stage(Some("voting"), Some(scene));
            let vote_parts: Vec<VotePart<'_>> = parts
                .iter()
                .map(|p| VotePart {
                    obj_id: p.obj_id(),
                    mesh: &p.mesh,
                    diameter_m: p.model.diameter_m,
                })
                .collect();
            let vf = VoteFrame { intrinsics: k, rgb: &f.rgb };
            vote(&vf, &mut out.results, &vote_parts, model, &VoteParams::default())
                .map_err(|source| ReasonerError::Vote { scene, source })?;
        }
        let seconds = started.elapsed().as_secs_f64();
        // The next scene after a pick starts from this one (with the voted poses); the
        // stored copy also gets the notes and doubts below.
        let mut results = out.results.clone();
        if let Some(d) = results.diagnostics.as_mut() {
            if job.after_pick && !cfg.incremental {
                d.note = "after a pick: reasoned in full ([reason] incremental = false)".into();
            }
        }
        *previous = Some(Reasoned { intrinsics: k, depth_m: depth.clone(), masks, output: out });
        let mode = results.diagnostics.as_ref().map_or(ReasoningMode::Full, |d| d.mode);
        self.apply_doubts(&mut results);
        self.metrics.observe(&results, seconds);
        self.set_stage(Some("storing"), Some(scene));
        let posed = results.objects.len();
        let unposed = results.unposed.len();
        let stored = repo
            .set_pose_results(scene, results)
            .map_err(|source| ReasonerError::Store { scene, source })?;
        if !stored {
            tracing::info!("scene {scene} was deleted while it was reasoned about");
            return Ok(());
        }
        {
            let mut s = lock(&self.status);
            s.reasoned += 1;
            s.last_scene_id = Some(scene);
            s.last_seconds = Some(seconds);
            s.last_finished_unix_ms = Some(now_unix_ms());
            s.mode = mode;
            s.masks = Some(origin);
        }
        tracing::info!("scene {scene}: {posed} poses, {unposed} unposed in {seconds:.2} s");
        publish(SceneEvent::PosesReady { scene_id: scene, poses: posed, unposed, seconds });
        Ok(())
    }

    /// Marks the poses near the pending failed grasps doubtful, then forgets them.
    fn apply_doubts(&self, results: &mut PoseResults) {
        let doubts = std::mem::take(&mut *lock(&self.doubts));
        mark_doubtful(results, &doubts);
    }
}

/// Marks the poses of `results` within [`DOUBT_RADIUS_M`] of any of `cam_positions_m`
/// doubtful; returns whether any was marked.
pub fn mark_doubtful(results: &mut PoseResults, cam_positions_m: &[[f64; 3]]) -> bool {
    let mut marked = false;
    for (i, o) in results.objects.iter().enumerate() {
        let near = cam_positions_m
            .iter()
            .any(|p| (Vector3::from(*p) - Vector3::from(o.cam_t_obj_m)).norm() <= DOUBT_RADIUS_M);
        let Ok(i) = u32::try_from(i) else { continue };
        if near && !results.doubtful.contains(&i) {
            results.doubtful.push(i);
            marked = true;
        }
    }
    marked
}

/// The rayon pool MoPR runs in: its own threads at `priority` (also the worker thread, which
/// calls this), so the global pool and the request handlers never queue behind a scene.
/// `None` (logged) when the pool cannot be built: reasoning then shares the global pool at
/// normal priority.
fn reasoning_pool(priority: ReasoningPriority) -> Option<rayon::ThreadPool> {
    if let Err(e) = lower_reasoning_thread(priority) {
        tracing::warn!("reasoning worker keeps normal priority ({priority:?} refused): {e}");
    }
    rayon::ThreadPoolBuilder::new()
        .thread_name(|i| format!("reason-{i}"))
        .start_handler(move |_| {
            if let Err(e) = lower_reasoning_thread(priority) {
                tracing::warn!(
                    "a reasoning thread keeps normal priority ({priority:?} refused): {e}"
                );
            }
        })
        .build()
        .map_err(|e| tracing::warn!("reasoning shares the global thread pool: {e}"))
        .ok()
}

/// A [`CaptureTrigger`] that stores the latest frame and hands it to the reasoner.
pub struct ReasoningCapture<F> {
    source: F,
    repo: Arc<dyn SceneRepository>,
    reasoner: Option<Arc<Reasoner>>,
}

impl<F> ReasoningCapture<F>
where
    F: Fn() -> Option<Frame> + Send + Sync,
{
    /// Stores frames from `source` into `repo`, then queues them on `reasoner`.
    pub fn new(source: F, repo: Arc<dyn SceneRepository>, reasoner: Option<Arc<Reasoner>>) -> Self {
        Self { source, repo, reasoner }
    }
}

impl<F> CaptureTrigger for ReasoningCapture<F>
where
    F: Fn() -> Option<Frame> + Send + Sync,
{
    fn capture(&self, request: CaptureRequest) -> Result<SceneSummary, CaptureError> {
        let frame = (self.source)().ok_or(CaptureError::NoFrame)?;
        let Some(reasoner) = &self.reasoner else {
            return Ok(self.repo.insert(captured_scene(frame, request.note))?);
        };
        let summary = self.repo.insert(captured_scene(frame.clone(), request.note))?;
        reasoner.submit(summary.id, frame, false);
        Ok(summary)
    }
}
