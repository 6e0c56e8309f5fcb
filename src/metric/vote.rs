//! Sliding-window voting (paper §III-C, self-training stage; DESIGN §6): the learned metric
//! chooses among MoPR's final candidates {T}.
//!
//! The image is cut into S×S windows with stride S (S = 800·l_max + 50 px, the training
//! crop; [`grid_windows`] with origin 0). In each window every candidate of every object the
//! window contains (≥ `min_object_fraction`·S² visible pixels at T') is rendered with the
//! other objects at T' and scored against the camera's crop; the top [`DEFAULT_TOP_VOTES`]
//! (10) of the window get 10, 9, …, 1 votes (paper: "the top 10 candidates will be voted as
//! 10, 9, ..., 1"). Per object the candidate with the most votes over all windows is its
//! pseudo-label; ties go to the better Ẽ (candidates come in MoPR's order, the Ẽ choice
//! first), and an object that gets no vote (no window contains it, or it never makes a
//! window's top 10) keeps MoPR's pose, score and source.
//!
//! Our readings where the paper is silent:
//! - The top 10 are ranked over all candidates of the window (the paper ranks "among all the
//!   candidates"), so an object with better-matching candidates takes more of that window's
//!   votes; votes only compare candidates of the same object in the end.
//! - Mixed totes use the S of the largest part, so every part fits its windows; the depth
//!   normalization uses the same diameter.
//! - [`VoteMode::Single`] ('Ours-s'): each candidate is cropped alone, centred on its own
//!   render; its object's candidates are ranked by score, i.e. the best score wins.
//! - The reported score of a voted pose is its metric score s₀ mapped from [−1, 1] to [0, 1],
//!   averaged over the windows that contain it (what the metric thinks of the pose it chose).

use std::collections::BTreeMap;

use nalgebra::Isometry3;
use rayon::prelude::*;

use crate::geometry::Intrinsics;
use crate::metric::crop::{CropError, CropPreparer};
use crate::metric::data::window::{centred_window, gray_crop, grid_windows, render_planes};
use crate::metric::data::{MetricDataError, DEFAULT_MIN_OBJECT_FRACTION};
use crate::metric::model::{MetricModel, MetricModelError};
use crate::metric::MetricIo;
use crate::render::{
    CropWindow, RenderError, RenderInput, RenderInstance, RenderMesh, RenderParams, Renderer,
};
use crate::results::{Candidate, PoseResults, PoseSource, StoredPose};

/// Candidates of a window that get votes (paper: the top 10 get 10…1).
pub const DEFAULT_TOP_VOTES: usize = 10;

/// Errors of voting.
#[derive(Debug, thiserror::Error)]
pub enum VoteError {
    /// A posed object whose part was not given.
    #[error("object {obj_id} is posed but its part was not given to the vote")]
    UnknownPart {
        /// BOP object id.
        obj_id: u32,
    },
    /// The inputs disagree with each other.
    #[error("vote input {what}: {detail}")]
    BadInput {
        /// Which input.
        what: &'static str,
        /// What is wrong.
        detail: String,
    },
    /// Rendering a window failed.
    #[error("rendering window ({x0}, {y0})")]
    Render {
        /// Window left, px.
        x0: u32,
        /// Window top, px.
        y0: u32,
        /// The renderer's error.
        #[source]
        source: RenderError,
    },
    /// Cutting the crops failed.
    #[error(transparent)]
    Planes(#[from] MetricDataError),
    /// Preparing the network inputs failed.
    #[error(transparent)]
    Crop(#[from] CropError),
    /// Scoring failed.
    #[error(transparent)]
    Model(#[from] MetricModelError),
}

/// Multi-object windows (ours) or single-object crops ('Ours-s').
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VoteMode {
    /// Sliding windows, every object rendered (ours).
    #[default]
    Multi,
    /// One crop per candidate, centred on it, only its object rendered.
    Single,
}

/// Parameters of the vote (defaults: the paper's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoteParams {
    /// Candidates of a window that get votes ([`DEFAULT_TOP_VOTES`]).
    pub top_votes: usize,
    /// Visible area at T' that makes an object "contained" in a window, as a fraction of S²
    /// (the training data's rule, [`DEFAULT_MIN_OBJECT_FRACTION`]).
    pub min_object_fraction: f64,
    /// Windows or single-object crops.
    pub mode: VoteMode,
}

impl Default for VoteParams {
    fn default() -> Self {
        Self {
            top_votes: DEFAULT_TOP_VOTES,
            min_object_fraction: DEFAULT_MIN_OBJECT_FRACTION,
            mode: VoteMode::Multi,
        }
    }
}

/// A part the vote can render.
#[derive(Debug, Clone, Copy)]
pub struct VotePart<'a> {
    /// BOP object id.
    pub obj_id: u32,
    /// Its render mesh.
    pub mesh: &'a RenderMesh,
    /// Its diameter l_max, metres.
    pub diameter_m: f64,
}

/// The camera image the candidates are compared with.
#[derive(Debug, Clone, Copy)]
pub struct VoteFrame<'a> {
    /// Intrinsics (and image size).
    pub intrinsics: Intrinsics,
    /// RGB8, row-major.
    pub rgb: &'a [u8],
}

/// What the vote did, per object of the results (in their order).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VoteSummary {
    /// Windows (or single crops) scored.
    pub windows: usize,
    /// (render, image) pairs scored.
    pub pairs: usize,
    /// Per object: votes of each candidate, in the candidates' order before the vote.
    pub votes: Vec<Vec<u32>>,
    /// Per object: index of the winner in that order (0 = MoPR's choice kept).
    pub winner: Vec<usize>,
}

/// One scored pair: (object, candidate) and the metric's score.
type Scored = (usize, usize, f32);

/// Runs the vote over `results` (MoPR's poses with their candidate sets) and rewrites each
/// object's pose to its winner ([`PoseSource::MoprMetric`]), with the votes stored in its
/// candidates. Objects without candidates vote with their pose as the only one; an object
/// that got no vote at all keeps MoPR's pose, score and source.
///
/// # Errors
/// An object whose part is missing, inputs of the wrong size, render or model failures.
pub fn vote(
    frame: &VoteFrame<'_>,
    results: &mut PoseResults,
    parts: &[VotePart<'_>],
    model: &MetricModel,
    params: &VoteParams,
) -> Result<VoteSummary, VoteError> {
    let k = frame.intrinsics;
    let pixels = k.width as usize * k.height as usize;
    if frame.rgb.len() != 3 * pixels {
        return Err(VoteError::BadInput {
            what: "rgb",
            detail: format!("{} bytes for a {}x{} RGB8 image", frame.rgb.len(), k.width, k.height),
        });
    }
    let mut summary = VoteSummary::default();
    if results.objects.is_empty() {
        return Ok(summary);
    }
    let objects = posed_objects(results, parts)?;
    let diameter_m = objects.iter().map(|o| o.part.diameter_m).fold(0.0, f64::max);
    let io = model.io();
    let s = io.window_px(diameter_m).ok_or_else(|| VoteError::BadInput {
        what: "parts",
        detail: format!("diameter {diameter_m} m gives no window size"),
    })?;
    if s > k.width || s > k.height {
        return Err(VoteError::BadInput {
            what: "image",
            detail: format!("{}x{} is smaller than the window S = {s}", k.width, k.height),
        });
    }
    let ctx = Context {
        frame,
        io,
        prep: CropPreparer::new(io, s)?,
        objects: &objects,
        diameter_m,
        min_px: ((params.min_object_fraction * f64::from(s) * f64::from(s)).ceil() as u32).max(1),
        render: RenderParams { edges: false, ..RenderParams::default() },
        model,
    };
    let n = objects.len();
    let mut votes: Vec<Vec<u32>> = objects.iter().map(|o| vec![0; o.candidates.len()]).collect();
    let mut score_sum: Vec<Vec<(f64, u32)>> =
        objects.iter().map(|o| vec![(0.0, 0); o.candidates.len()]).collect();
    let per_window: Vec<Vec<Scored>> = match params.mode {
        VoteMode::Multi => grid_windows(&k, s, (0, 0))
            .par_iter()
            .map_init(Renderer::new, |r, w| ctx.window_scores(r, w))
            .collect::<Result<_, _>>()?,
        VoteMode::Single => (0..n)
            .into_par_iter()
            .map_init(Renderer::new, |r, i| ctx.single_scores(r, i))
            .collect::<Result<_, _>>()?,
    };
    for mut scored in per_window.into_iter().filter(|w| !w.is_empty()) {
        summary.windows += 1;
        summary.pairs += scored.len();
        for &(i, c, sc) in &scored {
            score_sum[i][c].0 += f64::from(sc);
            score_sum[i][c].1 += 1;
        }
        match params.mode {
            VoteMode::Multi => {
                scored.sort_by(|a, b| b.2.total_cmp(&a.2).then((a.0, a.1).cmp(&(b.0, b.1))));
                for (rank, &(i, c, _)) in scored.iter().take(params.top_votes).enumerate() {
                    votes[i][c] += (params.top_votes - rank) as u32;
                }
            }
            VoteMode::Single => {
                if let Some(&(i, c, _)) =
                    scored.iter().max_by(|a, b| a.2.total_cmp(&b.2).then(b.1.cmp(&a.1)))
                {
                    votes[i][c] += params.top_votes as u32;
                }
            }
        }
    }
    for (i, o) in objects.iter().enumerate() {
        // Most votes; ties to the earlier (better-Ẽ) candidate.
        let winner = votes[i]
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(&a.0)))
            .map_or(0, |(c, _)| c);
        apply(&mut results.objects[o.index], o, &votes[i], winner, score_sum[i][winner]);
        summary.winner.push(winner);
    }
    summary.votes = votes;
    Ok(summary)
}

/// One posed object as the vote sees it.
struct VoteObject<'a> {
    /// Index in `results.objects`.
    index: usize,
    part: VotePart<'a>,
    /// T' (the current pose).
    current: Isometry3<f64>,
    /// Its candidates in MoPR's order (the current pose alone when it kept none).
    candidates: Vec<Candidate>,
    /// The candidates' poses, converted once (every window renders them).
    poses: Vec<Isometry3<f64>>,
    /// Whether MoPR kept a candidate set (else `candidates` is the current pose alone).
    kept_set: bool,
}

fn posed_objects<'a>(
    results: &PoseResults,
    parts: &[VotePart<'a>],
) -> Result<Vec<VoteObject<'a>>, VoteError> {
    results
        .objects
        .iter()
        .enumerate()
        .map(|(index, o)| {
            let part = *parts
                .iter()
                .find(|p| p.obj_id == o.obj_id)
                .ok_or(VoteError::UnknownPart { obj_id: o.obj_id })?;
            let current = o.cam_t_obj();
            let kept_set = !o.candidates.is_empty();
            let candidates = if kept_set {
                o.candidates.clone()
            } else {
                vec![Candidate {
                    pose: StoredPose::from_isometry(&current),
                    elbo: f64::NAN,
                    votes: None,
                }]
            };
            let poses = candidates.iter().map(|c| c.pose.to_isometry()).collect();
            Ok(VoteObject { index, part, current, candidates, poses, kept_set })
        })
        .collect()
}

/// Writes the winner and the votes into the object's record: the winner first, the other
/// candidates after it in their order.
fn apply(
    o: &mut crate::results::ObjectPose,
    object: &VoteObject<'_>,
    votes: &[u32],
    winner: usize,
    (score_sum, score_n): (f64, u32),
) {
    let mut voted: Vec<Candidate> = object
        .candidates
        .iter()
        .zip(votes)
        .map(|(c, &v)| Candidate { votes: Some(v), ..*c })
        .collect();
    let w = voted.remove(winner);
    voted.insert(0, w);
    // No window gave this object a vote: MoPR's choice and score stand, and say so.
    if votes.iter().any(|&v| v > 0) {
        o.cam_r_obj = w.pose.cam_r_obj;
        o.cam_t_obj_m = w.pose.cam_t_obj_m;
        o.source = PoseSource::MoprMetric;
        if score_n > 0 {
            o.score = ((score_sum / f64::from(score_n) + 1.0) / 2.0).clamp(0.0, 1.0);
        }
    }
    // A lone pose kept no candidate set; do not invent one.
    if object.kept_set {
        o.candidates = voted;
    }
}

/// What every window needs.
struct Context<'a> {
    frame: &'a VoteFrame<'a>,
    io: &'a MetricIo,
    prep: CropPreparer,
    objects: &'a [VoteObject<'a>],
    diameter_m: f64,
    min_px: u32,
    render: RenderParams,
    model: &'a MetricModel,
}

impl Context<'_> {
    fn render_into(
        &self,
        renderer: &mut Renderer,
        win: &CropWindow,
        instances: &[RenderInstance<'_>],
        out: &mut Vec<f32>,
    ) -> Result<(), VoteError> {
        let input =
            RenderInput { intrinsics: self.frame.intrinsics, instances, window: Some(*win) };
        let rendered = renderer
            .render(&input, &self.render)
            .map_err(|source| VoteError::Render { x0: win.x0, y0: win.y0, source })?;
        let planes = render_planes(self.io, rendered)?;
        self.prep.push_render(&planes.depth, &planes.shade, self.diameter_m, out)?;
        Ok(())
    }

    fn image_input(&self, win: &CropWindow, pairs: usize) -> Result<Vec<f32>, VoteError> {
        let gray = gray_crop(self.io, self.frame.rgb, self.frame.intrinsics.width, win)?;
        let mut one = Vec::with_capacity(self.prep.input_len());
        self.prep.push_image(&gray, &mut one)?;
        Ok(one.repeat(pairs))
    }

    /// Scores of every candidate of every object contained in `win` (empty when none is).
    fn window_scores(
        &self,
        renderer: &mut Renderer,
        win: &CropWindow,
    ) -> Result<Vec<Scored>, VoteError> {
        let mut instances: Vec<RenderInstance<'_>> = self
            .objects
            .iter()
            .map(|o| RenderInstance { mesh: o.part.mesh, cam_t_obj: o.current })
            .collect();
        let input = RenderInput {
            intrinsics: self.frame.intrinsics,
            instances: &instances,
            window: Some(*win),
        };
        let base = renderer.render(&input, &self.render).map_err(|source| VoteError::Render {
            x0: win.x0,
            y0: win.y0,
            source,
        })?;
        let contained: Vec<usize> = base
            .stats()
            .iter()
            .enumerate()
            .filter(|(_, st)| st.pixel_count >= self.min_px)
            .map(|(i, _)| i)
            .collect();
        if contained.is_empty() {
            return Ok(Vec::new());
        }
        let mut keys = Vec::new();
        let mut render = Vec::new();
        for &i in &contained {
            for (c, pose) in self.objects[i].poses.iter().enumerate() {
                instances[i].cam_t_obj = *pose;
                self.render_into(renderer, win, &instances, &mut render)?;
                keys.push((i, c));
            }
            instances[i].cam_t_obj = self.objects[i].current;
        }
        let image = self.image_input(win, keys.len())?;
        let scores = self.model.score(&render, &image)?;
        Ok(keys.into_iter().zip(scores).map(|((i, c), s)| (i, c, s)).collect())
    }

    /// 'Ours-s': each candidate of object `i` alone, in a window centred on its render.
    fn single_scores(&self, renderer: &mut Renderer, i: usize) -> Result<Vec<Scored>, VoteError> {
        let o = &self.objects[i];
        let k = &self.frame.intrinsics;
        let s = self.prep.window_px() as u32;
        let centre = o.part.mesh.bounding_sphere().centre;
        let mut by_window: BTreeMap<(u32, u32), Vec<usize>> = BTreeMap::new();
        for (c, pose) in o.poses.iter().enumerate() {
            let Some(uv) = k.project(&(pose * centre)) else { continue };
            if let Some(w) = centred_window(k, s, uv.x, uv.y) {
                by_window.entry((w.x0, w.y0)).or_default().push(c);
            }
        }
        let mut out = Vec::new();
        for ((x0, y0), cands) in by_window {
            let win = CropWindow { x0, y0, width: s, height: s };
            let mut render = Vec::new();
            for &c in &cands {
                let inst = [RenderInstance { mesh: o.part.mesh, cam_t_obj: o.poses[c] }];
                self.render_into(renderer, &win, &inst, &mut render)?;
            }
            let image = self.image_input(&win, cands.len())?;
            let scores = self.model.score(&render, &image)?;
            out.extend(cands.into_iter().zip(scores).map(|(c, sc)| (i, c, sc)));
        }
        Ok(out)
    }
}
