//! The `glint` binary: the appliance's command line. `anyhow` lives here only; library
//! modules return their own error types.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};

mod cli;

/// glint: 6-D pose of shiny metal parts in a tote, from a low-cost RGB-D camera.
#[derive(Parser, Debug)]
#[command(name = "glint", version, about)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The main job on the embedded default: part library as BOP models + pictures.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "demo")]
        out: PathBuf,
    },
    /// The procedural part library.
    Parts {
        #[command(subcommand)]
        command: PartsCommand,
    },
    /// The appliance daemon: camera capture, scene store, HTTP API and dashboard.
    Serve {
        /// TOML config (see systemd/glint.example.toml). Without it: a local run on
        /// 127.0.0.1:8080, store in ./glint-store, a one-off token printed at start.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Camera: `sim[:PART]`, `replay:DIR` (a BOP folder) or `realsense[:SERIAL]`.
        #[arg(long, default_value = "sim")]
        camera: String,
        /// Scene store folder (overrides the config's `store.path`).
        #[arg(long)]
        store: Option<PathBuf>,
    },
    /// Scene store maintenance: find damage, keep every readable scene (daemon stopped).
    Store {
        #[command(subcommand)]
        command: StoreCommand,
    },
    /// The store's scenes as a BOP dataset of pseudo-labels: scene_gt.json from the stored
    /// poses, scene_pseudo_labels.json with scores, uncertainty and pick outcomes (daemon
    /// stopped).
    Export(cli::ExportArgs),
    /// Simulated totes (physics drop, metal shading, D415-like depth) as a BOP dataset.
    Synth {
        /// Parts of the embedded library, comma-separated, or `all` (see `glint parts list`);
        /// `--scenes` scenes each, with consecutive scene ids (with `--mixed`: `--scenes`
        /// totes that each hold all of them).
        #[arg(long, value_delimiter = ',', conflicts_with = "models")]
        parts: Vec<String>,
        /// A BOP models folder instead (with --obj-id).
        #[arg(long, requires = "obj_id")]
        models: Option<PathBuf>,
        /// Object id(s) in --models, comma-separated (like several --parts).
        #[arg(long, value_delimiter = ',')]
        obj_id: Vec<u32>,
        /// Mixed totes (issue #14): every tote holds instances of all the given parts, split
        /// between them (seeded); `scene_gt.json` carries each instance's obj_id.
        #[arg(long)]
        mixed: bool,
        /// Pick sequences: each scene is one tote imaged N + 1 times, each image after one
        /// more part is picked and the rest re-settle (`pick_sequence.json` names the picks).
        #[arg(long, value_name = "N")]
        pick_sequence: Option<usize>,
        /// Which part each pick of --pick-sequence takes.
        #[arg(long, value_enum, default_value_t = cli::PickOrderArg::Top, requires = "pick_sequence")]
        pick_order: cli::PickOrderArg,
        /// Offset the camera of every image after the first by a small seeded jitter (up to
        /// 5 mm, 0.5°) instead of keeping it fixed.
        #[arg(long, requires = "pick_sequence")]
        camera_jitter: bool,
        /// Number of scenes.
        #[arg(long, default_value_t = 3)]
        scenes: u32,
        /// Seed: the same seed gives byte-identical files.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output dataset root.
        #[arg(long)]
        out: PathBuf,
        /// Also write preview contact sheets (RGB, LC/HC depth, masks, GT overlay).
        #[arg(long)]
        preview: bool,
        /// Id of the first scene: append to an existing dataset (e.g. dense piles after
        /// sparse ones; its models are kept). Scene `id` uses seed `seed + id`.
        #[arg(long, default_value_t = 0)]
        first_scene_id: u32,
        /// Pile size, density and LC model.
        #[command(flatten)]
        scene: cli::SceneArgs,
    },
    /// Load a mesh file (PLY/OBJ/STL) and print what it is (or what is wrong with it).
    Mesh {
        /// The mesh file.
        file: PathBuf,
        /// Millimetres in the file (BOP models) rather than metres.
        #[arg(long)]
        mm: bool,
    },
    /// Evaluate a BOP results CSV against a BOP dataset's ground truth (ADD-S < 0.1·d).
    Eval {
        /// BOP dataset root (with models/ and split folders).
        #[arg(long)]
        dataset: PathBuf,
        /// Results CSV (`scene_id,im_id,obj_id,score,R,t,time`).
        #[arg(long)]
        results: PathBuf,
        /// Only this split (default: all).
        #[arg(long)]
        split: Option<String>,
        /// Use ADD for non-symmetric parts instead of ADD-S for all (BOP "ad").
        #[arg(long)]
        add_for_asymmetric: bool,
        /// Recall over GT instances at least this visible (`visib_fract` of
        /// scene_gt_info.json); recall over those ≥ 0.1 (the BOP targets) is shown too, and
        /// estimates matched to instances under 0.1 visible count neither way. 0: every
        /// instance counts, and scenes without scene_gt_info.json are accepted.
        #[arg(long, default_value_t = glint::eval::matching::DEFAULT_MIN_VISIB)]
        min_visib: f64,
        /// A pose is correct when its ADD-S error is below this fraction of the diameter
        /// (BOP: 0.1; stricter values tell apart choices that 0.1 does not).
        #[arg(long, default_value_t = glint::eval::pose_error::DEFAULT_CORRECT_FRACTION_OF_DIAMETER)]
        correct_fraction: f64,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// How often the GT rotation is among the top-K LINE-2D hypotheses on simulated totes,
    /// with and without the occlusion mask (issue #4).
    EvalHypotheses(cli::EvalHypothesesArgs),
    /// MoPR (paper Algorithm 1) on a BOP dataset: poses of every instance as a BOP results
    /// CSV, with ablations and baselines, candidate sets and previews (issue #12).
    Reason(Box<cli::ReasonArgs>),
    /// Where each GT instance is lost in `glint reason --candidates` output, and how often the
    /// occlusion latents agree with the GT front/back relation (issue #12).
    AnalyzeReason(cli::AnalyzeReasonArgs),
    /// Instance-mask quality (COCO mask AP50/AP75, mean IoU) of `mask_pred/` and of the
    /// classical segmenter against `mask_visib/`, with its time per frame (issue #17).
    SegmentEval(cli::SegmentEvalArgs),
    /// Training data of the perceptual metric (paper §III-C): per crop window, renders of T⁰
    /// and k' perturbations with their window Chamfer errors, and the camera's gray crop.
    MetricData(cli::MetricDataArgs),
    /// Re-votes the candidate sets of `glint reason --candidates` with a perceptual metric
    /// (paper §III-C sliding-window voting) and writes the chosen poses as BOP results.
    Vote(cli::VoteArgs),
    /// Loads a perceptual metric model through the ONNX Runtime library and scores a batch:
    /// checks the setup (library path, version, model contract).
    MetricCheck(cli::MetricCheckArgs),
}

#[derive(Subcommand, Debug)]
enum StoreCommand {
    /// Verify every scene's files and the index; name what is damaged (exit 1 if anything).
    Check {
        #[command(flatten)]
        target: StoreTarget,
    },
    /// Repair: move damaged scenes to quarantine/ (or rebuild a damaged index from the
    /// scene folders), keeping every readable scene.
    Salvage {
        #[command(flatten)]
        target: StoreTarget,
    },
}

/// Which store a `glint store` command works on.
#[derive(clap::Args, Debug)]
struct StoreTarget {
    /// Daemon config whose `store.path` (and retention) to use.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The store folder (overrides the config's).
    #[arg(long)]
    store: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Subcommand, Debug)]
enum PartsCommand {
    /// List the parts with their sizes and symmetries.
    List,
    /// Write the library as a BOP `models/` folder (obj_XXXXXX.ply in mm + models_info.json).
    Export {
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Render every part from several viewpoints to PNG pictures.
    Render {
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
}

fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Demo { out } => cli::demo(&out),
        Command::Parts { command } => match command {
            PartsCommand::List => cli::parts_list(),
            PartsCommand::Export { out } => cli::parts_export(&out).map(|_| ()),
            PartsCommand::Render { out } => cli::parts_render(&out),
        },
        Command::Serve { config, camera, store } => {
            cli::serve(config.as_deref(), &camera, store.as_deref())
        }
        Command::Store { command } => match command {
            StoreCommand::Check { target } => {
                cli::store_check(target.config.as_deref(), target.store.as_deref(), target.json)
            }
            StoreCommand::Salvage { target } => {
                cli::store_salvage(target.config.as_deref(), target.store.as_deref(), target.json)
            }
        },
        Command::Export(args) => cli::export(&args),
        Command::Synth {
            parts,
            models,
            obj_id,
            mixed,
            pick_sequence,
            pick_order,
            camera_jitter,
            scenes,
            seed,
            out,
            preview,
            first_scene_id,
            scene,
        } => {
            let sources = cli::part_sources(&parts, models, obj_id)?;
            let params = scene.scene_params()?;
            let sequence =
                pick_sequence.map(|picks| cli::sequence_params(picks, pick_order, camera_jitter));
            cli::synth(&cli::SynthJob {
                sources,
                scenes,
                seed,
                out,
                preview,
                first_scene_id,
                params,
                mixed,
                sequence,
            })
        }
        Command::Mesh { file, mm } => cli::mesh_info(&file, mm),
        Command::Eval {
            dataset,
            results,
            split,
            add_for_asymmetric,
            min_visib,
            correct_fraction,
            json,
        } => {
            let opts = cli::EvalOptions {
                split: split.as_deref(),
                add_for_asymmetric,
                min_visib,
                correct_fraction,
                json,
            };
            cli::eval(&dataset, &results, &opts)
                .with_context(|| format!("evaluating {}", results.display()))
        }
        Command::EvalHypotheses(args) => cli::eval_hypotheses(&args),
        Command::Reason(args) => cli::reason(&args),
        Command::AnalyzeReason(args) => cli::analyze_reason(&args),
        Command::SegmentEval(args) => cli::segment_eval(&args),
        Command::MetricData(args) => cli::metric_data(&args),
        Command::Vote(args) => cli::vote_candidates(&args),
        Command::MetricCheck(args) => cli::metric_check(&args),
    }
}

/// Exit status of a run stopped by a damaged scene store (sysexits' `EX_DATAERR`): the systemd
/// unit does not restart on it (`RestartPreventExitStatus=`), the operator runs
/// `glint store salvage` first.
const EXIT_STORE_DAMAGED: u8 = 65;

fn main() -> ExitCode {
    let args = Args::parse();
    cli::logging::init();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // The one report of a fatal error: on the terminal for a user, and in the journal
            // at ERROR when the daemon runs under systemd. Each cause once.
            let text = cli::logging::error_chain(&e);
            if cli::logging::to_journal() {
                tracing::error!("{text}");
            } else {
                eprintln!("glint: {text}");
            }
            let damaged = e.chain().any(|c| {
                c.downcast_ref::<glint::store::StoreError>().is_some_and(|s| s.is_damage())
            });
            if damaged {
                ExitCode::from(EXIT_STORE_DAMAGED)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
