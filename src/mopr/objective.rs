//! The objective of one candidate (paper §III-B-2, Eq. 12–15; DESIGN §5.2): every loss
//! becomes a Gibbs likelihood `p = exp(−γ·L)/Z`, and with the other objects at their current
//! poses T' the softened ELBO of object i's candidate T_i is (Z dropped, as for the NLL)
//!
//! `Ẽ(T_i) = −γ_D·L_D(i) − γ_B·Σ_j L_B(i, j) − γ_C·Σ_j L_C(i, j)`
//!
//! subject to `R_i ∈ B({R*_i})` and the Δ_thr translation bound ([`super::pose_mixture`]),
//! tested on the sample before local ICP or on the refined candidate ([`super::BoundCheck`]).
//! The terms of other pairs do not depend on T_i and are left out of the ranking. The
//! original ELBO of the ablation (Eq. 14) adds L* = γ_L·R_lm(T_i) with the expected occlusion
//! mask (the constant `ln p(u)` dropped) and no bounds. Candidates failing the paper's
//! "conservative thresholds" are rejected: any collision beyond the tolerance (L_C > 0) and
//! L_D above the depth threshold (the paper's 5 mm, ours 7 mm: [`super::depth::DEFAULT_DEPTH_THRESHOLD_M`]).
//!
//! One evaluation renders the candidate alone in the object's window and composites it with
//! the other objects rendered once at T' (a z-test, identical to rendering them together), so
//! what the others hide is not "visible"; the rendered id map gives E_r/O_r by the one
//! boundary definition of [`crate::vision::boundary`], the rendered depth the points of L_D.

use std::time::Instant;

use nalgebra::{Isometry3, Point3};

use super::boundary::{boundary_loss, EdgeField};
use super::collision::collision_loss;
use super::depth::{chamfer, Chamfer};
use super::pose_mixture::Bounds;
use super::scene::{Instance, Pair, Scene};
use super::{BoundCheck, MoprError, MoprParams, Objective, PartModel};
use crate::geometry::{InstanceId, NO_INSTANCE};
use crate::linemod::templates::TemplateSet;
use crate::registration::icp::{self, IcpWorkspace};
use crate::registration::lattice::PointLattice;
use crate::render::{RenderInput, RenderInstance, RenderParams, Renderer};
use crate::vision::{BoundaryWorkspace, Image, InstanceBoundaries};

/// Local id of the candidate in an object's window render; the other objects are 1, 2, ….
pub const CANDIDATE_ID: InstanceId = 0;

/// Seconds spent per stage (summed over calls).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageSeconds {
    /// Step 3: LINE-2D top-K hypotheses.
    pub hypotheses: f64,
    /// Eq. 13 scores and L* terms.
    pub linemod_scores: f64,
    /// Local ICP of the samples.
    pub icp: f64,
    /// Rendering candidates and the other objects.
    pub render: f64,
    /// L_C.
    pub collision: f64,
    /// L_D.
    pub depth: f64,
    /// L_B.
    pub boundary: f64,
    /// SaL-BGMM fits and sampling.
    pub salbgmm: f64,
}

impl StageSeconds {
    /// Adds another tally.
    pub fn add(&mut self, o: &StageSeconds) {
        self.hypotheses += o.hypotheses;
        self.linemod_scores += o.linemod_scores;
        self.icp += o.icp;
        self.render += o.render;
        self.collision += o.collision;
        self.depth += o.depth;
        self.boundary += o.boundary;
        self.salbgmm += o.salbgmm;
    }

    /// As (name, seconds) rows.
    pub fn rows(&self) -> [(&'static str, f64); 8] {
        [
            ("hypotheses", self.hypotheses),
            ("linemod_scores", self.linemod_scores),
            ("icp", self.icp),
            ("render", self.render),
            ("collision", self.collision),
            ("depth", self.depth),
            ("boundary", self.boundary),
            ("salbgmm", self.salbgmm),
        ]
    }
}

/// Why a candidate was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Rotation outside B({R*}).
    RotationBound,
    /// Projected translation more than Δ_thr from B({t*}).
    TranslationBound,
    /// L_C > 0 with some object.
    Collision,
    /// L_D above the threshold.
    Depth,
}

/// The terms of one candidate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Terms {
    /// L_D, m.
    pub depth_m: f64,
    /// Σ_j L_B(i, j).
    pub boundary: f64,
    /// Σ_j L_C(i, j).
    pub collision: f64,
    /// R_lm with the expected occlusion mask (original-ELBO ablation only).
    pub linemod: Option<f64>,
    /// Rendered visible pixels of the candidate inside the window.
    pub visible_px: usize,
    /// Silhouette agreement of the visible render with the instance mask, 0–1:
    /// `|R ∩ M| / (|M| + |R on background|)`, R the candidate's visible pixels, M the mask;
    /// render pixels on another instance's mask count neither way (a mask merge, a neighbour
    /// posed wrong). Not a term of Ẽ: it enters the reliability score only (module docs of
    /// [`super::reason`]), because L_D, restricted to the mask, does not see a candidate whose
    /// silhouette leaves it.
    pub silhouette: f64,
}

/// A candidate with its objective.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scored {
    /// The pose after local ICP.
    pub cam_t_obj: Isometry3<f64>,
    /// Its objective (Ẽ, or E for the ablation); higher is better.
    pub elbo: f64,
    /// The terms.
    pub terms: Terms,
    /// `None` when it passes every threshold and bound.
    pub rejected: Option<Rejection>,
}

/// Another object at its current pose, as object i's evaluation sees it.
#[derive(Debug, Clone, Copy)]
pub struct Neighbour<'a> {
    /// Its instance index.
    pub index: usize,
    /// Its part.
    pub part: &'a PartModel,
    /// Its current pose T'.
    pub cam_t_obj: Isometry3<f64>,
}

/// Everything an evaluation of object i's candidates reads.
pub struct Context<'a> {
    /// The prepared image.
    pub scene: &'a Scene,
    /// The object.
    pub index: usize,
    /// The part assumed for it.
    pub part: &'a PartModel,
    /// The other objects with a pose whose render or collision may interact with i.
    pub neighbours: Vec<Neighbour<'a>>,
    /// The bounds of Eq. 15 (`None` disables them).
    pub bounds: Option<&'a Bounds>,
    /// The expected occluded-boundary mask (dilated, crop coordinates) for the L* term.
    pub expected_mask: Option<&'a Image<u8>>,
    /// Parameters.
    pub params: &'a MoprParams,
    /// The other objects rendered at T' in i's window: depth and local ids (`k + 1` for
    /// `neighbours[k]`).
    layer_depth: Vec<f32>,
    layer_ids: Vec<InstanceId>,
    /// Pairs (i, j) with j posed: the pair, whether i is the pair's `i`, j's local id.
    pairs: Vec<(&'a Pair, bool, InstanceId)>,
}

/// Reusable buffers of evaluations (one per worker thread).
#[derive(Debug, Default)]
pub struct Workspace {
    renderer: Renderer,
    ids: Vec<InstanceId>,
    depth: Vec<f32>,
    rendered: PointLattice,
    bounds_map: InstanceBoundaries,
    boundary_ws: BoundaryWorkspace,
    e_bits: Vec<u8>,
    o_bits: Vec<u8>,
    field_i: EdgeField,
    field_j: EdgeField,
    icp: IcpWorkspace,
    source: Vec<Point3<f64>>,
    /// Stage times of the evaluations run with this workspace.
    pub seconds: StageSeconds,
}

impl Workspace {
    /// Fresh buffers.
    pub fn new() -> Self {
        Self { bounds_map: InstanceBoundaries::empty(), ..Self::default() }
    }
}

fn instance_of(scene: &Scene, i: usize) -> &Instance {
    &scene.instances[i]
}

impl<'a> Context<'a> {
    /// Builds the context and renders the other objects once in i's window.
    ///
    /// # Errors
    /// Rendering errors.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        scene: &'a Scene,
        index: usize,
        part: &'a PartModel,
        neighbours: Vec<Neighbour<'a>>,
        bounds: Option<&'a Bounds>,
        expected_mask: Option<&'a Image<u8>>,
        params: &'a MoprParams,
        ws: &mut Workspace,
    ) -> Result<Self, MoprError> {
        let inst = instance_of(scene, index);
        let n = inst.window.pixel_count();
        let (mut layer_depth, mut layer_ids) = (vec![0.0f32; n], vec![NO_INSTANCE; n]);
        if !neighbours.is_empty() {
            let t = Instant::now();
            let instances: Vec<RenderInstance<'_>> = neighbours
                .iter()
                .map(|nb| RenderInstance { mesh: &nb.part.mesh, cam_t_obj: nb.cam_t_obj })
                .collect();
            let input = RenderInput {
                intrinsics: scene.intrinsics,
                instances: &instances,
                window: Some(inst.window),
            };
            let rp = RenderParams { normals: false, edges: false, ..RenderParams::default() };
            let out = ws.renderer.render(&input, &rp)?;
            layer_depth.copy_from_slice(out.depth_m());
            for (d, &s) in layer_ids.iter_mut().zip(out.instance_ids()) {
                *d = if s == NO_INSTANCE { NO_INSTANCE } else { s + 1 };
            }
            ws.seconds.render += t.elapsed().as_secs_f64();
        }
        let mut pairs = Vec::new();
        for (k, nb) in neighbours.iter().enumerate() {
            if let Some(p) = scene.pair(index, nb.index) {
                pairs.push((p, p.i == index, (k + 1) as InstanceId));
            }
        }
        Ok(Self {
            scene,
            index,
            part,
            neighbours,
            bounds,
            expected_mask,
            params,
            layer_depth,
            layer_ids,
            pairs,
        })
    }

    fn instance(&self) -> &Instance {
        instance_of(self.scene, self.index)
    }

    /// Local ICP of a sample against the object's observed cloud (point-to-plane, 4 mm);
    /// the sample itself when ICP cannot run (too few correspondences keep the input pose).
    pub fn refine(&self, cam_t_obj: &Isometry3<f64>, ws: &mut Workspace) -> Isometry3<f64> {
        let t = Instant::now();
        self.part.front_samples(cam_t_obj, &mut ws.source);
        let out = if ws.source.is_empty() {
            *cam_t_obj
        } else {
            match icp::run(
                &self.instance().target,
                &ws.source,
                cam_t_obj,
                &self.params.icp,
                &mut ws.icp,
            ) {
                Ok(r) => r.target_t_source,
                // Only reachable for non-finite poses; the sample is then rejected by depth.
                Err(_) => *cam_t_obj,
            }
        };
        ws.seconds.icp += t.elapsed().as_secs_f64();
        out
    }

    /// Renders the candidate into `ws.ids`/`ws.depth` composited with the other objects.
    fn render(&self, cam_t_obj: &Isometry3<f64>, ws: &mut Workspace) -> Result<(), MoprError> {
        let t = Instant::now();
        let inst = self.instance();
        let instances = [RenderInstance { mesh: &self.part.mesh, cam_t_obj: *cam_t_obj }];
        let input = RenderInput {
            intrinsics: self.scene.intrinsics,
            instances: &instances,
            window: Some(inst.window),
        };
        let rp = RenderParams { normals: false, edges: false, ..RenderParams::default() };
        let out = ws.renderer.render(&input, &rp)?;
        ws.ids.clear();
        ws.depth.clear();
        for ((&zc, &idc), (&zl, &idl)) in out
            .depth_m()
            .iter()
            .zip(out.instance_ids())
            .zip(self.layer_depth.iter().zip(&self.layer_ids))
        {
            let cand = idc != NO_INSTANCE && zc > 0.0 && (idl == NO_INSTANCE || zc < zl);
            if cand {
                ws.ids.push(CANDIDATE_ID);
                ws.depth.push(zc);
            } else {
                ws.ids.push(idl);
                ws.depth.push(zl);
            }
        }
        ws.seconds.render += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// L_D of the candidate rendered last (module docs of [`super::depth`]).
    fn depth_term(&self, ws: &mut Workspace) -> (Chamfer, usize, f64) {
        let t = Instant::now();
        let inst = self.instance();
        let win = inst.window;
        let k = &self.scene.intrinsics;
        let s = inst.stride;
        let visible = ws.ids.iter().filter(|&&id| id == CANDIDATE_ID).count();
        let (mut inside, mut on_background) = (0usize, 0usize);
        for ((&id, &m), &fg) in ws.ids.iter().zip(&inst.mask_window).zip(&inst.foreground_window) {
            if id == CANDIDATE_ID {
                inside += usize::from(m);
                on_background += usize::from(!fg);
            }
        }
        let denominator = inst.mask_window_px + on_background;
        let silhouette = if denominator == 0 { 0.0 } else { inside as f64 / denominator as f64 };
        let (x0, y0) = inst.observed.pixel(0, 0);
        ws.rendered.reset(
            k,
            x0,
            y0,
            (win.x0 + win.width) as usize,
            (win.y0 + win.height) as usize,
            s,
        );
        let (cols, rows) = ws.rendered.dims();
        let ww = win.width as usize;
        for b in 0..rows {
            for a in 0..cols {
                let (gx, gy) = ws.rendered.pixel(a, b);
                let p = (gy - win.y0 as usize) * ww + gx - win.x0 as usize;
                if ws.ids[p] == CANDIDATE_ID && inst.mask_window[p] {
                    ws.rendered.set(
                        a,
                        b,
                        k.deproject(gx as f64, gy as f64, f64::from(ws.depth[p])),
                    );
                }
            }
        }
        let c = chamfer(&ws.rendered, &inst.observed, self.params.chamfer_clip_m);
        ws.seconds.depth += t.elapsed().as_secs_f64();
        (c, visible, silhouette)
    }

    /// Σ_j L_B(i, j) of the candidate rendered last.
    fn boundary_term(&self, ws: &mut Workspace) -> Result<f64, MoprError> {
        if self.pairs.is_empty() {
            return Ok(0.0);
        }
        let t = Instant::now();
        let win = self.instance().window;
        let (ww, wh) = (win.width as usize, win.height as usize);
        ws.bounds_map.compute_into(&ws.ids, ww, wh, &self.params.boundary, &mut ws.boundary_ws)?;
        let mut sum = 0.0;
        for &(pair, i_first, other) in &self.pairs {
            let pw = pair.window;
            let n = pw.width * pw.height;
            let fill = |a: InstanceId,
                        b: InstanceId,
                        field: &mut EdgeField,
                        e: &mut Vec<u8>,
                        o: &mut Vec<u8>| {
                e.clear();
                e.resize(n, 0);
                o.clear();
                o.resize(n, 0);
                if let Some(ov) = ws.bounds_map.overlap(a, b) {
                    for (list, bits) in [(&ov.extended, &mut *e), (&ov.overlapping, &mut *o)] {
                        for p in list {
                            let (gx, gy) =
                                (win.x0 as usize + p.x as usize, win.y0 as usize + p.y as usize);
                            if gx >= pw.x
                                && gy >= pw.y
                                && gx < pw.x + pw.width
                                && gy < pw.y + pw.height
                            {
                                bits[(gy - pw.y) * pw.width + gx - pw.x] = 1;
                            }
                        }
                    }
                }
                field.compute(e, o, pw.width, pw.height);
            };
            fill(CANDIDATE_ID, other, &mut ws.field_i, &mut ws.e_bits, &mut ws.o_bits);
            fill(other, CANDIDATE_ID, &mut ws.field_j, &mut ws.e_bits, &mut ws.o_bits);
            let (obs_i, obs_j) = if i_first {
                (&pair.observed_i, &pair.observed_j)
            } else {
                (&pair.observed_j, &pair.observed_i)
            };
            sum += boundary_loss(obs_i, &ws.field_i, obs_j, &ws.field_j, self.params.lambda);
        }
        ws.seconds.boundary += t.elapsed().as_secs_f64();
        Ok(sum)
    }

    /// Σ_j L_C(i, j), and whether any pair exceeds 0.
    fn collision_term(&self, cam_t_obj: &Isometry3<f64>, ws: &mut Workspace) -> (f64, bool) {
        let t = Instant::now();
        let mut sum = 0.0;
        let mut any = false;
        for nb in &self.neighbours {
            let l =
                collision_loss(&self.part.collision, cam_t_obj, &nb.part.collision, &nb.cam_t_obj);
            sum += l;
            any |= l > 0.0;
        }
        ws.seconds.collision += t.elapsed().as_secs_f64();
        (sum, any)
    }

    /// The bounding constraints of Eq. 15 on a pose (softened objective only): which one it
    /// breaks, `None` inside both (or without bounds).
    pub fn outside_bounds(&self, cam_t_obj: &Isometry3<f64>) -> Option<Rejection> {
        let b = self.bounds.filter(|_| self.params.ablation.objective == Objective::Softened)?;
        if !b.contains_rotation(&cam_t_obj.rotation.to_rotation_matrix()) {
            return Some(Rejection::RotationBound);
        }
        let (t, k) = (&cam_t_obj.translation.vector, &self.scene.intrinsics);
        (!b.translation_ok(t, k, self.params.translation_bound_px))
            .then_some(Rejection::TranslationBound)
    }

    /// The objective of one (already refined) candidate (module docs); the bounds are tested
    /// here only under [`BoundCheck::Candidate`].
    ///
    /// # Errors
    /// Rendering or image errors.
    pub fn evaluate(
        &self,
        cam_t_obj: &Isometry3<f64>,
        ws: &mut Workspace,
    ) -> Result<Scored, MoprError> {
        let p = self.params;
        let ab = &p.ablation;
        let mut terms = Terms::default();
        let reject = |rejected: Rejection, terms: Terms| Scored {
            cam_t_obj: *cam_t_obj,
            elbo: f64::NEG_INFINITY,
            terms,
            rejected: Some(rejected),
        };
        if p.bound_check == BoundCheck::Candidate {
            if let Some(r) = self.outside_bounds(cam_t_obj) {
                return Ok(reject(r, terms));
            }
        }
        if ab.collision {
            let (sum, any) = self.collision_term(cam_t_obj, ws);
            terms.collision = sum;
            if any {
                return Ok(reject(Rejection::Collision, terms));
            }
        }
        self.render(cam_t_obj, ws)?;
        let (c, visible, silhouette) = self.depth_term(ws);
        terms.silhouette = silhouette;
        terms.depth_m = c.loss_m();
        terms.visible_px = visible;
        if terms.depth_m > p.depth_threshold_m {
            return Ok(reject(Rejection::Depth, terms));
        }
        if ab.boundary {
            terms.boundary = self.boundary_term(ws)?;
        }
        let mut elbo =
            -p.gamma_d * terms.depth_m - p.gamma_b * terms.boundary - p.gamma_c * terms.collision;
        if ab.objective == Objective::OriginalElbo {
            let t = Instant::now();
            let lm = &self.instance().lm;
            let r = linemod_score(&self.part.templates, lm, cam_t_obj, self.expected_mask);
            ws.seconds.linemod_scores += t.elapsed().as_secs_f64();
            terms.linemod = r;
            elbo += p.gamma_l * r.unwrap_or(0.0);
        }
        Ok(Scored { cam_t_obj: *cam_t_obj, elbo, terms, rejected: None })
    }
}

/// R_lm of a pose on an instance's LINE-2D crop with a mask of excluded features; `None`
/// when nothing is visible (or the set has no metadata).
pub fn linemod_score(
    templates: &TemplateSet,
    lm: &super::scene::InstanceLinemod,
    cam_t_obj: &Isometry3<f64>,
    masked_out: Option<&Image<u8>>,
) -> Option<f64> {
    templates
        .score_pose(&lm.prepared, &lm.intrinsics, cam_t_obj, masked_out)
        .ok()
        .flatten()
        .map(|s| f64::from(s.similarity))
}
