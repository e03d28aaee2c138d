//! The `countertop` command line (`run`, `status`, `shard`, `cache`, `synth`, `propose`, `bench`, `inspect`, `compare`, `reproduce`), as a library so that a user's own `main` can register
//! plugins and then offer the very same commands:
//!
//! ```no_run
//! fn main() -> std::process::ExitCode {
//!     let mut registry = countertop_runner::builtin_registry();
//!     // registry.clusterers.register("my_clusterer", countertop_traits::factory(...));
//!     countertop_cli::main_with(registry)
//! }
//! ```

use anyhow::{Context as _, Result, bail};
use clap::{Parser, Subcommand};
use countertop_runner::stages::Progress;
use countertop_runner::{CacheChoice, RunOptions, run};
use countertop_synth::Preset;
use countertop_traits::Registry;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub mod bench_alexnet;
pub mod bench_meanshift;
pub mod bench_proposals;
pub mod bench_real;
pub mod bench_rpn;
pub mod bench_scale;
pub mod cache_cmd;
pub mod compare;
pub mod dataset;
pub mod peers;
pub mod propose;
pub mod reproduce;

use cache_cmd::cache_command;

/// countertop: a workbench for multi-view RGB-D object instance detection (GMU Kitchens).
#[derive(Debug, Parser)]
#[command(name = "countertop", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
    /// Threads for the work (default: every core, or RAYON_NUM_THREADS); worker processes of
    /// the `local` executor share them out.
    #[arg(long, global = true, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub threads: Option<u64>,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run an experiment file and write a run directory (run.rrd, config.toml, results.json,
    /// results.md, plots, env.json).
    #[command(
        after_help = "Examples:\n  countertop run experiments/smoke.toml\n  countertop run experiments/smoke.toml --set clusterer.kind=euclidean --set experiment.seed=3\n  countertop run experiments/smoke.toml --out /tmp/run1\n  countertop run experiments/smoke.toml --cache /scratch/countertop-cache\n  countertop run experiments/smoke.toml --spawn          # watch it live in a viewer\n\nStages whose inputs did not change are loaded from the stage cache (~/.cache/countertop, or\n$COUNTERTOP_CACHE, or [cache] dir); the same command on an interrupted run continues it.\n\nThen: rerun <run dir>/run.rrd"
    )]
    Run {
        /// The experiment file (TOML; see experiments/ and the book's experiment files page).
        experiment: PathBuf,
        /// Override a value: KEY=VALUE with a dotted key, e.g. `proposals.radii_m=[0.02]`.
        /// The value is TOML; a bare word is a string. Repeatable.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Write the run here instead of recordings/<experiment>/<timestamp>/ (must not exist
        /// or be empty).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// No progress bars.
        #[arg(long, short)]
        quiet: bool,
        /// The reduced schedule: apply the file's `experiment.reduced` overrides first (a
        /// quick run of a long experiment, as CI runs it).
        #[arg(long)]
        reduced: bool,
        /// The stage cache folder (default: the experiment's `[cache] dir`, else
        /// `$COUNTERTOP_CACHE`, else ~/.cache/countertop).
        #[arg(long, value_name = "DIR", conflicts_with = "no_cache")]
        cache: Option<PathBuf>,
        /// Run every stage and keep nothing (an interrupted run then starts over).
        #[arg(long)]
        no_cache: bool,
        /// Where the stages' shards run: `inline` (this process; the default) or `local`
        /// (worker processes on this machine, `--jobs` at a time). Sets `executor.kind`.
        #[arg(long, value_name = "KIND")]
        executor: Option<String>,
        /// Worker processes of the `local` executor. Sets `executor.jobs`.
        #[arg(long, value_name = "N")]
        jobs: Option<u64>,
        /// With `--executor slurm`: follow the jobs with a progress bar until the run is
        /// finished (without it, `run` returns once they are submitted and prints their ids).
        #[arg(long)]
        wait: bool,
        /// Start a Rerun viewer and stream the recording to it as the run goes (run.rrd is
        /// written all the same).
        #[arg(long, conflicts_with = "connect")]
        spawn: bool,
        /// Stream the recording to a running viewer or server (`HOST:PORT`, e.g. 127.0.0.1:9876,
        /// or a `rerun+http://HOST:PORT/proxy` URL), besides run.rrd.
        #[arg(long, value_name = "ADDR")]
        connect: Option<String>,
    },
    /// How far an unfinished run is: per stage, its shards done (in the stage cache), and for
    /// a run on Slurm, running, pending and failed ones, with each failed shard's log.
    #[command(after_help = "Example:\n  countertop status recordings/table4_detection/<timestamp>.partial")]
    Status {
        /// The run directory (`<dir>.partial`, or the `<dir>` it becomes).
        run_dir: PathBuf,
        /// The stage cache folder (default: as `run`).
        #[arg(long, value_name = "DIR")]
        cache: Option<PathBuf>,
    },
    /// Compute one shard of a run (what the executors run; see `shards.json` in the run
    /// directory): every stage it needs comes from the stage cache, its result goes there.
    #[command(
        after_help = "Example:\n  countertop shard recordings/table4_detection/<timestamp>.partial detection_training 3"
    )]
    Shard {
        /// The run directory (`<dir>.partial`).
        run_dir: PathBuf,
        /// The stage (dataset, poses, fusion, proposals, detection_training, detection_scoring).
        stage: String,
        /// Which of its shards (from 0, as `shards.json` lists them).
        index: usize,
        /// The stage cache folder (default: as `run`).
        #[arg(long, value_name = "DIR")]
        cache: Option<PathBuf>,
        /// No progress lines.
        #[arg(long, short)]
        quiet: bool,
    },
    /// The stage cache: list its entries, their size, remove old ones.
    #[command(
        after_help = "Examples:\n  countertop cache ls\n  countertop cache du --cache /scratch/countertop-cache\n  countertop cache gc --older-than 30 --max-size 20"
    )]
    Cache {
        /// What to do.
        #[command(subcommand)]
        what: CacheCommand,
    },
    /// Generate the built-in benchmark and write it to disk in the real datasets' layouts
    /// (GMU Kitchens: colour, millimetre depth, VOC boxes, a COLMAP model at unknown scale, 3D
    /// segments; BigBird turntables with masks; background kitchens; Washington RGB-D Scenes v2
    /// easy scenes, their objects in the Washington RGB-D Object layout (rgbd-dataset/) and
    /// table tops without them (table_backgrounds/); the true poses and scale apart under truth/).
    #[command(after_help = "Example:\n  countertop synth --preset tiny --seed 0 --out data/tiny")]
    Synth {
        /// `tiny` (one kitchen, 12 frames at 240x135: tests), `small` (nine kitchens, 60 frames at
        /// 640x360: the demo) or `paper` (Table 1's frame counts at 1920x1080).
        #[arg(long, default_value = "tiny")]
        preset: String,
        /// Seed; scene k uses seed + k.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output directory (must not exist or be empty).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
    /// Single-view 3D proposals for one RGB-D pair of your own: its cloud, planes (Hough),
    /// mean-shift clusters, cuboids, boxes. Writes proposals.json (boxes, cuboids, planes),
    /// proposals.png (the best boxes drawn) and propose.rrd (a recording of it all) into --out.
    #[command(
        after_help = "Examples:\n  countertop propose --color rgb_1.png --depth depth_1.png --depth-units-per-m 1000 \\\n      --intrinsics 1047.76,1051.17,959.26,529.11 --out /tmp/props\n  countertop propose --config experiments/smoke.toml --color rgb_1.png --depth depth_1.png \\\n      --intrinsics 1047.76,1051.17,959.26,529.11 --out /tmp/props\n  countertop propose --color tests/real/pcl/office/office1.pcd --out /tmp/props   # an organized PCD cloud\n\nThen: rerun /tmp/props/propose.rrd"
    )]
    Propose(propose::ProposeArgs),
    /// Benchmarks that print a table (timings as ratios against a baseline of the same run).
    #[command(after_help = "Example:\n  countertop bench render --frames 8")]
    Bench {
        /// What to measure.
        #[command(subcommand)]
        what: BenchCommand,
    },
    /// The paper's tables in one command: runs each table's experiment file (through the stage
    /// cache: a second call loads what the first computed) and writes report.md and report.html
    /// (every table with the paper's beside ours, each of the paper's findings with whether it
    /// holds here and by how much, the recall-vs-IoU figures, AP per class, settings, versions).
    #[command(
        after_help = "Examples:\n  countertop reproduce --reduced                 # every table, quickly (as CI runs it)\n  countertop reproduce --preset small            # the full schedule on the small benchmark\n  countertop reproduce --tables 2,3 --out /tmp/repro\n\nThen open <out>/report.html (self-contained) or read <out>/report.md."
    )]
    Reproduce {
        /// The paper's tables, comma separated (Table 1 comes with Table 2's run).
        #[arg(long, default_value = "1,2,3,4,5")]
        tables: String,
        /// The built-in benchmark's preset for every table (`tiny`, `small`, `paper`; default:
        /// each experiment file's own).
        #[arg(long)]
        preset: Option<String>,
        /// Each experiment file's reduced schedule (a quick check, not comparable with the paper).
        #[arg(long)]
        reduced: bool,
        /// The report's folder (default recordings/reproduce/<timestamp>; must not exist or be
        /// empty, unless an interrupted reproduce with the same arguments made it: it continues).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// The folder of the paper's experiment files.
        #[arg(long, value_name = "DIR", default_value = "experiments/paper")]
        experiments: PathBuf,
        /// The stage cache folder (default: as `run`).
        #[arg(long, value_name = "DIR")]
        cache: Option<PathBuf>,
        /// No progress bars.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Compare two finished runs: the configuration keys that differ (as `--set` names them), and
    /// each method's recall and each baseline's mAP in both, with the change in points (B minus A).
    #[command(
        after_help = "Examples:\n  countertop compare recordings/smoke/<timestamp A> recordings/smoke/<timestamp B>\n  countertop compare /tmp/run1 /tmp/run2 --json"
    )]
    Compare {
        /// Run A (the reference).
        a: PathBuf,
        /// Run B.
        b: PathBuf,
        /// Print JSON instead of Markdown.
        #[arg(long)]
        json: bool,
    },
    /// Describe a run directory, a recording (.rrd), or a dataset folder of any kind: frames,
    /// poses, camera, depth units, boxes per object (and, for GMU Kitchens, the paper's Table 1).
    #[command(
        after_help = "Examples:\n  countertop inspect recordings/smoke/<timestamp>\n  countertop inspect run.rrd --json\n  countertop inspect data/tiny\n  countertop inspect tests/real/shelf_tote\n  countertop inspect tests/real/pcl --kind rgbd_folder"
    )]
    Inspect {
        /// A run directory, an .rrd file, or a dataset folder of any kind (`countertop synth`
        /// output, GMU Kitchens, Washington RGB-D, Shelf & Tote, TUM, Redwood, BigBird, a folder
        /// of one's own frames).
        path: PathBuf,
        /// The dataset kind to read a folder as (default: the first that finds scenes in it).
        #[arg(long)]
        kind: Option<String>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// `countertop cache ...`.
#[derive(Debug, Subcommand)]
pub enum CacheCommand {
    /// Every entry: stage, shard, size, age, key.
    Ls {
        /// The cache folder (default: $COUNTERTOP_CACHE, else ~/.cache/countertop).
        #[arg(long, value_name = "DIR")]
        cache: Option<PathBuf>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Size per stage, and in all.
    Du {
        /// The cache folder.
        #[arg(long, value_name = "DIR")]
        cache: Option<PathBuf>,
    },
    /// Remove entries older than `--older-than` days, then the oldest until the cache is under
    /// `--max-size` GB; and what interrupted runs left behind (a day old or more).
    Gc {
        /// The cache folder.
        #[arg(long, value_name = "DIR")]
        cache: Option<PathBuf>,
        /// Remove entries written more than this many days ago.
        #[arg(long, value_name = "DAYS")]
        older_than: Option<f64>,
        /// Then remove the oldest entries until the cache holds at most this many GB.
        #[arg(long, value_name = "GB")]
        max_size: Option<f64>,
        /// Say what would be removed, remove nothing.
        #[arg(long)]
        dry_run: bool,
    },
}

/// The benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Rendering speed of the built-in benchmark at each preset's resolution, on one thread
    /// and on all.
    #[command(after_help = "Example:\n  countertop bench render --frames 8")]
    Render {
        /// Frames rendered per resolution (a quarter of them at 1920x1080).
        #[arg(long, default_value_t = 8)]
        frames: usize,
    },
    /// Our mean shift against a vectorised NumPy/SciPy mean shift of the same algorithm and
    /// scikit-learn's `MeanShift(bin_seeding=True)`, each on one thread and on all, over a
    /// range of input sizes (a fused `small` kitchen with its larger planes removed, cut or
    /// copied to each size at the same density), with the pipeline's parameters: times,
    /// ratios, agreement of the labels (adjusted Rand index) and each side's growth exponent.
    #[command(
        after_help = "Examples:\n  cargo run --release -- bench meanshift\n  countertop bench meanshift --sizes 2000,20000 --bandwidth-m 0.08\n\nPeers: pip install numpy scipy scikit-learn\n\nEnvironment:\n  PYTHON  the Python interpreter that has the peers (default: python3)"
    )]
    Meanshift {
        /// Input sizes in points, comma separated.
        #[arg(long, default_value = "2000,20000,200000,2000000", value_delimiter = ',')]
        sizes: Vec<usize>,
        /// Bandwidth in metres.
        #[arg(long, default_value_t = 0.05)]
        bandwidth_m: f64,
        /// scikit-learn runs up to this many points (its time grows past minutes).
        #[arg(long, default_value_t = 50_000)]
        sklearn_max_points: usize,
        /// Run ours only (no Python peers).
        #[arg(long)]
        skip_peers: bool,
        /// Experiment file whose [fusion], [planes] and [clusterer] are used.
        #[arg(long, default_value = "experiments/benchmark.toml")]
        experiment: PathBuf,
    },
    /// Each stage of the multi-view 3D proposals against a reference implementation, on one
    /// `small` kitchen fused as in the experiment file, in the same run: mean shift vs
    /// scikit-learn, the plane detector vs Open3D's `segment_plane` (share of the true plane
    /// points found), Selective Search vs OpenCV's (recall at IoU 0.5), and the whole
    /// pipeline's time. Peers that are not installed get a row saying so.
    #[command(
        after_help = "Examples:\n  countertop bench proposals --scene 0 --frames 6\n  countertop bench proposals --real tests/real/pcl        # real annotated frames\n  countertop bench proposals --real tests/real/pcl --set planes.hough.polish_iterations=1000\n\nPeers: pip install scikit-learn open3d opencv-contrib-python-headless\n\nEnvironment:\n  PYTHON  the Python interpreter that has the peers (default: python3)"
    )]
    Proposals {
        /// Which `small` kitchen (0 to 8).
        #[arg(long, default_value_t = 0)]
        scene: usize,
        /// Frames for the Selective Search comparison (spread over the scene's 60).
        #[arg(long, default_value_t = 6)]
        frames: usize,
        /// Run ours only (no Python peers).
        #[arg(long)]
        skip_peers: bool,
        /// Experiment file whose [fusion], [planes], [clusterer], [proposals] and [evaluation]
        /// are used (default: experiments/benchmark.toml; with --real,
        /// experiments/real/pcl.toml).
        #[arg(long)]
        experiment: Option<PathBuf>,
        /// A real annotated folder (an rgbd_folder dataset with boxes.toml, e.g.
        /// tests/real/pcl) instead of a built-in kitchen: per frame, every method's recall
        /// beside OpenCV's Selective Search, and plane coverage beside Open3D's.
        #[arg(long, value_name = "DIR")]
        real: Option<PathBuf>,
        /// With --real: override a value of the experiment file, as `run --set` does (e.g.
        /// `planes.hough.polish_iterations=1000`). Repeatable.
        #[arg(long = "set", value_name = "KEY=VALUE", requires = "real")]
        set: Vec<String>,
    },
    /// How the multi-view proposals grow with the cloud: one `small` kitchen fused from every
    /// pixel at ever smaller voxels (about 100k to 10 M points), the experiment file's
    /// planes, clusterer and proposals on each (projection into every frame included):
    /// seconds, peak memory, proposals, recall and each column's growth exponent.
    #[command(
        after_help = "Examples:\n  cargo run --release -- bench scale\n  countertop bench scale --voxels-mm 10,5 --experiment experiments/benchmark.toml"
    )]
    Scale {
        /// Fusion voxel sizes in millimetres, comma separated (one cloud each).
        #[arg(long, default_value = "14,10,7,5,3.5,2.5,1.7,1.2,0.8,0.4", value_delimiter = ',')]
        voxels_mm: Vec<f64>,
        /// Which `small` kitchen (0 to 8).
        #[arg(long, default_value_t = 0)]
        scene: usize,
        /// Experiment file whose [planes], [clusterer], [proposals] and [evaluation] are used.
        #[arg(long, default_value = "experiments/benchmark.toml")]
        experiment: PathBuf,
        /// The generator also runs on the fused cloud as it is (working_voxel_m = 0) for
        /// clouds up to this many points (its time grows faster).
        #[arg(long, default_value_t = 4_000_000)]
        unthinned_max_points: usize,
    },
    /// AlexNet training throughput (images/s) with burn's CPU backend against PyTorch CPU on
    /// the same architecture, batch and threads, with and without LRN, in one run.
    #[command(
        after_help = "Examples:\n  cargo run --release -- bench alexnet\n  countertop bench alexnet --archs alexnet_small --thread-counts 1,0\n\nPeer: pip install torch\n\nEnvironment:\n  PYTHON  the Python interpreter that has torch (default: python3)"
    )]
    Alexnet {
        /// Architectures, comma separated (`alexnet_small`, `alexnet`).
        #[arg(long, default_value = "alexnet_small,alexnet", value_delimiter = ',')]
        archs: Vec<String>,
        /// SGD steps timed per figure for alexnet_small (a fifth for alexnet, at least 1).
        #[arg(long, default_value_t = 10)]
        iterations: u64,
        /// Thread counts, comma separated (0: every core), for both sides.
        #[arg(long, default_value = "1,0", value_delimiter = ',')]
        thread_counts: Vec<usize>,
        /// Ours only (no PyTorch).
        #[arg(long)]
        skip_peers: bool,
    },
    /// Our region proposal network (burn) against torchvision's, trained on the same small
    /// kitchens with the same schedule: training time and recall at equal proposals per frame
    /// on held-out kitchens.
    #[command(
        after_help = "Examples:\n  cargo run --release -- bench rpn\n  countertop bench rpn --train-scenes 0,1 --test-scenes 2 --iterations 200 --threads 1\n\nPeer: pip install torch torchvision\n\nEnvironment:\n  PYTHON  the Python interpreter that has torch and torchvision (default: python3)"
    )]
    Rpn {
        /// Small kitchens trained on (0 to 8), comma separated (default: the paper's third
        /// fold's training kitchens).
        #[arg(long, default_value = "0,1,2,3,4,5", value_delimiter = ',')]
        train_scenes: Vec<usize>,
        /// Small kitchens tested on.
        #[arg(long, default_value = "6,7,8", value_delimiter = ',')]
        test_scenes: Vec<usize>,
        /// Every this many frames of a training kitchen is a training image.
        #[arg(long, default_value_t = 5)]
        frame_stride: u64,
        /// Every this many frames of a test kitchen is tested.
        #[arg(long, default_value_t = 5)]
        test_stride: usize,
        /// SGD steps (one image each).
        #[arg(long, default_value_t = 1000)]
        iterations: u64,
        /// The network input's short side (pixels).
        #[arg(long, default_value_t = 360)]
        short_side: u32,
        /// Ours only (no PyTorch).
        #[arg(long)]
        skip_peers: bool,
        /// The experiment whose seed and dataset are used.
        #[arg(long, default_value = "experiments/paper/table2_proposals.toml")]
        experiment: PathBuf,
    },
    /// Dense fusion throughput on the `small` preset's first kitchen (frames in memory),
    /// beside back-projection alone (the floor any fusion pays).
    #[command(after_help = "Example:\n  countertop bench fusion --frames 60")]
    Fusion {
        /// Frames fused.
        #[arg(long, default_value_t = 60)]
        frames: usize,
    },
}

/// The exit code when the reader of stdout goes away (`countertop inspect ... | head`), as a
/// shell's SIGPIPE would give.
pub const EXIT_BROKEN_PIPE: i32 = 141;

/// Parse the process arguments and run, with `registry` providing the plugin kinds. Errors go
/// to stderr with their context chain, and the exit code is 1 (2 for a wrong command line,
/// [`countertop_runner::interrupt::EXIT_CODE`] when stopped by Ctrl-C, [`EXIT_BROKEN_PIPE`]).
pub fn main_with(registry: Registry) -> ExitCode {
    // `countertop inspect ... | head`: a reader that closes the pipe ends the program quietly
    // (exit 141, as a shell's SIGPIPE would), not with a panic's backtrace.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if msg.contains("failed printing to stdout") && msg.contains("Broken pipe") {
            std::process::exit(EXIT_BROKEN_PIPE);
        }
        default_hook(info);
    }));
    let cli = Cli::parse();
    if let Some(n) = cli.threads
        && let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n as usize).build_global()
    {
        eprintln!("error: --threads {n}: {e}");
        return ExitCode::FAILURE;
    }
    if matches!(cli.command, Command::Run { .. } | Command::Shard { .. } | Command::Reproduce { .. }) {
        // Ctrl-C: stop at the next stage boundary, leaving the run resumable.
        let announce = "stopping after the stage being computed (Ctrl-C again to stop at once)";
        if let Err(e) = countertop_runner::interrupt::install(announce) {
            eprintln!("warning: cannot handle Ctrl-C ({e}); it will stop the run as a kill would");
        }
    }
    match execute(&registry, cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if countertop_runner::interrupt::is_interrupted(&e) => {
            eprintln!("{e}");
            for cause in e.chain().skip(1) {
                eprintln!("  ({cause})");
            }
            ExitCode::from(countertop_runner::interrupt::EXIT_CODE as u8)
        }
        Err(e) => {
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::FAILURE
        }
    }
}

/// Run a parsed command.
pub fn execute(registry: &Registry, cli: Cli) -> Result<()> {
    match cli.command {
        Command::Shard { run_dir, stage, index, cache, quiet } => {
            let cache = cache.map_or(CacheChoice::FromConfig, CacheChoice::Dir);
            countertop_runner::run_shard(registry, &run_dir, &stage, index, &cache, quiet)
        }
        Command::Status { run_dir, cache } => {
            let cache = cache.map_or(CacheChoice::FromConfig, CacheChoice::Dir);
            print!("{}", countertop_runner::status::status_text(registry, &run_dir, &cache)?);
            Ok(())
        }
        Command::Run {
            experiment,
            mut set,
            out,
            quiet,
            reduced,
            cache,
            no_cache,
            executor,
            jobs,
            wait,
            spawn,
            connect,
        } => {
            if let Some(kind) = executor {
                set.push(format!("executor.kind={kind}"));
            }
            if let Some(n) = jobs {
                set.push(format!("executor.jobs={n}"));
            }
            let cache = match (cache, no_cache) {
                (_, true) => CacheChoice::Off,
                (Some(d), false) => CacheChoice::Dir(d),
                (None, false) => CacheChoice::FromConfig,
            };
            let opts = RunOptions {
                overrides: set,
                out,
                command_line: std::env::args().collect(),
                quiet,
                reduced,
                cache,
                wait,
                viewer: match (spawn, connect) {
                    (true, _) => Some(countertop_record::Viewer::Spawn),
                    (false, Some(addr)) => Some(countertop_record::Viewer::Connect(addr)),
                    (false, None) => None,
                },
            };
            let out = run(registry, &experiment, &opts)?;
            if let Some(sub) = &out.submitted {
                let ids: Vec<&str> = sub.layers.iter().map(|l| l.1.as_str()).chain(sub.join.as_deref()).collect();
                println!("submitted to Slurm: jobs {}", ids.join(" "));
                println!("the run will be written to {}", out.dir.display());
                println!("follow it with: countertop status {}.partial (or squeue)", out.dir.display());
                return Ok(());
            }
            println!("run written to {}", out.dir.display());
            if let Some(p) = out.results.get("proposals").and_then(|p| p.as_object()) {
                for (method, rep) in p {
                    let ppf = rep.get("proposals_per_frame").and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
                    match rep.pointer("/recall_at_0.5/avg").and_then(|v| v.as_f64()) {
                        Some(avg) => {
                            // The figure without the transparent object (no depth on glass),
                            // and the paper's for a method it has (on its real kitchens); on
                            // a dataset's own objects, the figure on the solid ones alone.
                            let paper_objects = rep.get("gt_boxes").and_then(|g| g.as_object()).is_some_and(|g| {
                                g.keys().any(|k| countertop_core::BIGBIRD_OBJECTS.contains(&k.as_str()))
                            });
                            let without = rep
                                .pointer("/recall_at_0.5/avg_without_transparent")
                                .and_then(|v| v.as_f64())
                                .map_or(String::new(), |w| match paper_objects {
                                    true => format!(" ({:.1}% without the transparent object)", 100.0 * w),
                                    false => format!(" ({:.1}% on the solid objects)", 100.0 * w),
                                });
                            let paper = countertop_runner::paper::table2_row(method)
                                .filter(|_| paper_objects)
                                .map_or(String::new(), |r| {
                                    format!("; the paper, on GMU Kitchens: {:.1}% ({:.1}%)", r[11], r[12])
                                });
                            println!(
                                "  {method}: recall@0.5 {:.1}%{without} with {ppf:.0} proposals per frame{paper}",
                                100.0 * avg
                            )
                        }
                        None => println!("  {method}: no ground truth (recall n/a), {ppf:.0} proposals per frame"),
                    }
                }
            }
            if let Some(d) = out.results.get("detection").and_then(|d| d.as_object()) {
                for (baseline, rep) in d {
                    let map = rep.get("map").and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
                    let spread = match (rep.get("map_sd").and_then(|v| v.as_f64()), rep.get("replicates")) {
                        (Some(sd), Some(r)) => {
                            format!(" ± {:.1} over {} replicates", 100.0 * sd, r.as_array().map_or(0, |r| r.len()))
                        }
                        _ => String::new(),
                    };
                    println!("  {baseline}: mAP {:.1}%{spread}", 100.0 * map);
                }
            }
            if out.results.get("reduced").and_then(|v| v.as_bool()) == Some(true) {
                println!("  (the reduced schedule: a quick check, not comparable with a full run or the paper)");
            }
            println!("every table: {}", out.dir.join("results.md").display());
            println!("look at it with: rerun {}", out.dir.join("run.rrd").display());
            Ok(())
        }
        Command::Synth { preset, seed, out } => synth(&preset, seed, &out),
        Command::Cache { what } => cache_command(what),
        Command::Inspect { path, kind, json } => inspect(registry, &path, kind.as_deref(), json),
        Command::Reproduce { tables, preset, reduced, out, experiments, cache, quiet } => {
            let args = reproduce::ReproduceArgs {
                tables: reproduce::parse_tables(&tables)?,
                preset,
                reduced,
                out,
                experiments,
                cache: cache.map_or(CacheChoice::FromConfig, CacheChoice::Dir),
                quiet,
            };
            let dir = reproduce::reproduce(registry, &args)?;
            println!("report written to {}", dir.join("report.md").display());
            println!("and as one page: {}", dir.join("report.html").display());
            Ok(())
        }
        Command::Compare { a, b, json } => {
            let c = compare::compare(&a, &b)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&c)?);
            } else {
                print!("{}", compare::markdown(&c));
            }
            Ok(())
        }
        Command::Propose(args) => propose::propose(registry, &args),
        Command::Bench { what: BenchCommand::Render { frames } } => bench_render(frames),
        Command::Bench { what: BenchCommand::Fusion { frames } } => bench_fusion(frames),
        Command::Bench { what: BenchCommand::Alexnet { archs, iterations, thread_counts, skip_peers } } => {
            bench_alexnet::bench_alexnet(&bench_alexnet::AlexnetBenchArgs {
                archs,
                iterations,
                threads: thread_counts,
                skip_peers,
            })
        }
        Command::Bench {
            what:
                BenchCommand::Rpn {
                    train_scenes,
                    test_scenes,
                    frame_stride,
                    test_stride,
                    iterations,
                    short_side,
                    skip_peers,
                    experiment,
                },
        } => bench_rpn::bench_rpn(
            registry,
            &bench_rpn::RpnBenchArgs {
                train_scenes,
                test_scenes,
                frame_stride,
                test_stride,
                iterations,
                short_side,
                skip_peers,
                experiment,
            },
        ),
        Command::Bench { what: BenchCommand::Scale { voxels_mm, scene, experiment, unthinned_max_points } } => {
            bench_scale::bench_scale(
                registry,
                &bench_scale::ScaleBenchArgs { voxels_mm, scene, experiment, unthinned_max_points },
            )
        }
        Command::Bench {
            what: BenchCommand::Meanshift { sizes, bandwidth_m, sklearn_max_points, skip_peers, experiment },
        } => bench_meanshift::bench_meanshift(
            registry,
            &bench_meanshift::MeanshiftBenchArgs { sizes, bandwidth_m, experiment, sklearn_max_points, skip_peers },
        ),
        Command::Bench { what: BenchCommand::Proposals { real: Some(dir), experiment, skip_peers, set, .. } } => {
            let experiment = experiment.unwrap_or_else(bench_real::default_experiment);
            bench_real::bench_real(registry, &bench_real::RealBenchArgs { dir, experiment, skip_peers, set })
        }
        Command::Bench { what: BenchCommand::Proposals { scene, frames, skip_peers, experiment, real: None, .. } } => {
            let experiment = experiment.unwrap_or_else(|| PathBuf::from("experiments/benchmark.toml"));
            bench_proposals::bench_proposals(
                registry,
                &bench_proposals::ProposalsBenchArgs { scene, frames, skip_peers, experiment },
            )
        }
    }
}

pub(crate) fn parse_preset(name: &str) -> Result<Preset> {
    Preset::ALL.iter().find(|(n, _)| *n == name).map(|(_, p)| *p).ok_or_else(|| {
        anyhow::anyhow!(
            "--preset {name:?} is not a preset; known presets: {}",
            Preset::ALL.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
        )
    })
}

fn synth(preset: &str, seed: u64, out: &Path) -> Result<()> {
    let preset = parse_preset(preset)?;
    if out.exists() && std::fs::read_dir(out)?.next().is_some() {
        bail!("{}: already exists and is not empty; choose another --out", out.display());
    }
    // Written as `<out>.partial` and renamed when complete.
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "synth".into());
    let partial = out.with_file_name(format!("{name}.partial"));
    // Only what an interrupted `synth` left (its marker says so) is replaced; anything else
    // there is the user's.
    const MARKER: &str = ".countertop-synth";
    if partial.exists() {
        if !partial.join(MARKER).is_file() {
            bail!(
                "{}: exists and was not made by countertop synth (no {MARKER}); remove it or choose another --out",
                partial.display()
            );
        }
        std::fs::remove_dir_all(&partial).with_context(|| format!("removing {}", partial.display()))?;
    }
    std::fs::create_dir_all(&partial).with_context(|| format!("creating {}", partial.display()))?;
    std::fs::write(partial.join(MARKER), b"an unfinished countertop synth output\n")
        .with_context(|| format!("writing {}", partial.join(MARKER).display()))?;
    let scenes = countertop_synth::generate(preset, seed);
    let total: u64 = scenes.iter().map(|s| s.poses.len() as u64).sum();
    let pb = Progress::new(total, "rendering kitchens".into(), false);
    let started = std::time::Instant::now();
    let mut stats = Vec::new();
    for s in &scenes {
        stats.push(countertop_synth::write::write_kitchen(s, &partial, || pb.inc(1))?);
    }
    pb.finish_and_clear();
    let kitchen_secs = started.elapsed().as_secs_f64();
    record_synth(&scenes, &partial.join("synth.rrd"))?;
    let (tw, th, step) = countertop_synth::turntable::turntable_dimensions(preset);
    let pb = Progress::new(11 * 5 * (360 / step) as u64, "rendering turntables".into(), false);
    let turntable_images = countertop_synth::turntable::write_turntables(preset, &partial, || pb.inc(1))?;
    pb.finish_and_clear();
    let (nb, _, _) = countertop_synth::turntable::background_dimensions(preset);
    let pb = Progress::new(nb as u64, "rendering backgrounds".into(), false);
    let backgrounds = countertop_synth::turntable::write_backgrounds(preset, seed, &partial, || pb.inc(1))?;
    pb.finish_and_clear();
    let (ne, fe) = countertop_synth::washington::easy_dimensions(preset);
    let pb = Progress::new((ne * fe) as u64, "rendering easy scenes".into(), false);
    let easy_scenes = countertop_synth::washington::write_easy_scenes(preset, seed, &partial, || pb.inc(1))?;
    pb.finish_and_clear();
    let per_video = countertop_synth::washington_objects::frames_per_video(preset);
    let n_instances = countertop_synth::washington_objects::washington_instances().len();
    let pb = Progress::new((n_instances * 3 * per_video as usize) as u64, "rendering easy-scene objects".into(), false);
    let object_views = countertop_synth::washington_objects::write_washington_objects(preset, &partial, || pb.inc(1))?;
    pb.finish_and_clear();
    let (nt, _, _) = countertop_synth::washington_objects::table_background_dimensions(preset);
    let pb = Progress::new(nt as u64, "rendering table tops".into(), false);
    let table_backgrounds =
        countertop_synth::washington_objects::write_table_backgrounds(preset, seed, &partial, || pb.inc(1))?;
    pb.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    let manifest = serde_json::json!({
        "generator": "countertop synth",
        "version": env!("CARGO_PKG_VERSION"),
        "preset": preset,
        "seed": seed,
        "kitchens": stats,
        "turntable": { "images": turntable_images, "width": tw, "height": th, "angle_step_deg": step },
        "backgrounds": backgrounds,
        "easy_scenes": { "scenes": easy_scenes, "frames_per_scene": fe },
        "easy_objects": { "instances": n_instances, "views": object_views, "frames_per_video": per_video },
        "table_backgrounds": table_backgrounds,
    });
    std::fs::write(partial.join("synth.json"), serde_json::to_string_pretty(&manifest)?)
        .with_context(|| format!("writing {}", partial.join("synth.json").display()))?;
    std::fs::remove_file(partial.join(MARKER))
        .with_context(|| format!("removing {}", partial.join(MARKER).display()))?;
    if out.exists() {
        std::fs::remove_dir(out)?;
    }
    std::fs::rename(&partial, out).with_context(|| format!("moving {} to {}", partial.display(), out.display()))?;
    println!(
        "{} kitchens ({total} frames, {:.1} frames/s), {turntable_images} turntable images, {backgrounds} backgrounds, {easy_scenes} easy scenes, {object_views} easy-object views, {table_backgrounds} table tops written to {} in {secs:.1} s",
        scenes.len(),
        total as f64 / kitchen_secs.max(1e-9),
        out.display(),
    );
    Ok(())
}

/// Log what `synth` made: room and object geometry as points, the camera path with frustums,
/// and three frames per kitchen with their ground-truth boxes.
fn record_synth(scenes: &[countertop_synth::SynthScene], path: &Path) -> Result<()> {
    use countertop_record::{Recorder, colors, paths};
    let names: Vec<String> = scenes.iter().map(|s| s.name.clone()).collect();
    let rec = Recorder::to_file(path, "countertop-synth", 400_000, Some(countertop_record::blueprint(&names, &[])))?;
    for s in scenes {
        rec.scene_root(&s.name)?;
        let classes = countertop_synth::scene::class_set(&s.library);
        let (mut pos, mut rgb) = (Vec::new(), Vec::new());
        for p in &s.room {
            for q in countertop_synth::scene::surface_points(p, 0.04) {
                pos.push(q);
                rgb.push(p.base);
            }
        }
        let mut room = countertop_core::PointCloud::from_positions(pos);
        room.colors = Some(rgb);
        rec.cloud(&paths::fused(&s.name), &room, 0.01)?;
        for o in countertop_synth::scene::gt_objects(s, &classes) {
            let name = format!("{}_{}", classes.name(o.class), o.instance);
            let labels = vec![Some(o.class.0 as u32); o.segment_in_world_m.len()];
            rec.labelled_points(&paths::gt_segment(&s.name, &name), &o.segment_in_world_m, &labels, 0.003)?;
        }
        rec.camera_path(&paths::path(&s.name), &s.poses)?;
        for (f, pose) in s.poses.iter().enumerate() {
            rec.frustum(&paths::frustum(&s.name, &countertop_synth::scene::frame_name(f)), &s.intrinsics, pose, 0.08)?;
        }
        let n = s.poses.len();
        for f in [0, n / 2, n.saturating_sub(1)] {
            let r = countertop_synth::render_frame(s, &s.intrinsics, &s.poses[f], f);
            let boxes = countertop_synth::scene::frame_boxes(s, &classes, &r);
            rec.set_frame(f);
            rec.camera(&paths::camera(&s.name), &s.intrinsics, &s.poses[f])?;
            rec.rgb(&paths::rgb(&s.name), &r.color)?;
            rec.depth(&paths::depth(&s.name), &r.depth)?;
            let labels: Vec<String> = boxes.iter().map(|b| classes.short_name(b.class)).collect();
            rec.boxes2d(
                &paths::gt_boxes(&s.name),
                &boxes.iter().map(|b| b.bbox).collect::<Vec<_>>(),
                &labels,
                colors::GT,
            )?;
        }
        rec.reset_time();
    }
    rec.flush()?;
    Ok(())
}

pub(crate) fn parse_list(arg: &str, what: &str, n: Option<usize>) -> Result<Vec<f64>> {
    let v: Vec<f64> = arg
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| anyhow::anyhow!("{what} {arg:?}: expected comma-separated numbers"))?;
    if let Some(n) = n
        && v.len() != n
    {
        bail!("{what} {arg:?}: expected {n} numbers, found {}", v.len());
    }
    if v.is_empty() || v.iter().any(|x| !x.is_finite() || *x <= 0.0) {
        bail!("{what} {arg:?}: expected positive numbers");
    }
    Ok(v)
}

fn bench_fusion(frames: usize) -> Result<()> {
    use countertop_pipeline::fusion::{FusionParams, for_each_point, fuse};
    let mut synth = countertop_synth::generate(countertop_synth::Preset::Small, 0).remove(0);
    synth.poses.truncate(frames.max(1));
    eprintln!("rendering {} frames of {} ...", synth.poses.len(), synth.name);
    let scene = countertop_synth::to_scene(&synth);
    let n = scene.frames.len() as f64;
    println!("Dense fusion of {} frames at 640x360 ({}), frames per second", scene.frames.len(), scene.name);
    println!("| variant | fps | points out | vs back-projection only |");
    println!("|---|---|---|---|");
    let p1 = FusionParams { voxel_size_m: 0.01, max_depth_m: 4.0, pixel_stride: 1 };
    let t = std::time::Instant::now();
    let mut count = 0usize;
    for f in &scene.frames {
        let (Some(pose), Ok(img)) = (&f.world_from_camera, f.load()) else { continue };
        for_each_point(&img.color, &img.depth, &f.intrinsics, pose, &p1, |p, _| {
            count += std::hint::black_box(p[0]).is_finite() as usize;
        });
    }
    let base = n / t.elapsed().as_secs_f64();
    println!("| back-projection only | {base:.1} | {count} | 1.00x |");
    for (name, p) in [
        ("voxel 1 cm, every pixel", p1),
        ("voxel 1 cm, every 2nd pixel", FusionParams { pixel_stride: 2, ..p1 }),
        ("voxel 2 cm, every pixel", FusionParams { voxel_size_m: 0.02, ..p1 }),
    ] {
        let t = std::time::Instant::now();
        let (cloud, _) = fuse(&scene.frames, &p, |_| {})?;
        let fps = n / t.elapsed().as_secs_f64();
        println!("| {name} | {fps:.1} | {} | {:.2}x |", cloud.len(), fps / base);
    }
    Ok(())
}

/// Adjusted Rand index of two labelings (Hubert and Arabie), 1 for identical partitions.
pub fn adjusted_rand_index(a: &[i64], b: &[i64]) -> f64 {
    use std::collections::HashMap;
    let n = a.len().min(b.len()) as f64;
    let c2 = |x: f64| x * (x - 1.0) / 2.0;
    let mut table: HashMap<(i64, i64), f64> = HashMap::new();
    let (mut ra, mut rb): (HashMap<i64, f64>, HashMap<i64, f64>) = (HashMap::new(), HashMap::new());
    for (x, y) in a.iter().zip(b) {
        *table.entry((*x, *y)).or_default() += 1.0;
        *ra.entry(*x).or_default() += 1.0;
        *rb.entry(*y).or_default() += 1.0;
    }
    let sum_ij: f64 = table.values().map(|&v| c2(v)).sum();
    let (sa, sb): (f64, f64) = (ra.values().map(|&v| c2(v)).sum(), rb.values().map(|&v| c2(v)).sum());
    let expected = sa * sb / c2(n);
    let max = 0.5 * (sa + sb);
    if (max - expected).abs() < 1e-12 { 1.0 } else { (sum_ij - expected) / (max - expected) }
}

fn bench_render(frames: usize) -> Result<()> {
    use countertop_synth::scene::{FRAMES_IN_FLIGHT, render_batch};
    use countertop_synth::{Preset, generate, render_frame};
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    // Frames per second rendering `n` frames one at a time, or as the dataset stage does
    // (`FRAMES_IN_FLIGHT` at once).
    // The best of `REPEATS` rounds: on a shared machine the slower rounds measure the
    // neighbours.
    const REPEATS: usize = 3;
    let run = |preset: Preset, n: usize, batched: bool| -> f64 {
        let s = &generate(preset, 0)[0];
        let n = n.min(s.poses.len());
        let round = || {
            let t = std::time::Instant::now();
            if batched {
                let all: Vec<usize> = (0..n).collect();
                for batch in all.chunks(FRAMES_IN_FLIGHT) {
                    std::hint::black_box(render_batch(s, batch));
                }
            } else {
                for f in 0..n {
                    std::hint::black_box(render_frame(s, &s.intrinsics, &s.poses[f], f));
                }
            }
            n as f64 / t.elapsed().as_secs_f64()
        };
        (0..REPEATS).map(|_| round()).fold(0.0, f64::max)
    };
    let threads = rayon::current_num_threads();
    println!(
        "Rendering the built-in kitchens (colour with the camera model, depth with the sensor model, instance ids), frames per second, the best of {REPEATS} rounds ({})",
        crate::peers::build_profile()
    );
    println!(
        "| resolution | frames | fps, 1 thread | fps, {threads} threads, one frame at a time | fps, {threads} threads, {FRAMES_IN_FLIGHT} frames in flight (the dataset stage) | seconds per frame, so |"
    );
    println!("|---|---|---|---|---|---|");
    for (name, preset, n) in [
        ("240x135 (tiny)", Preset::Tiny, frames),
        ("640x360 (small)", Preset::Small, frames),
        ("1920x1080 (paper)", Preset::Paper, frames.div_ceil(2)),
    ] {
        let base = one.install(|| run(preset, n, false));
        let all = run(preset, n, false);
        let batched = run(preset, n, true);
        println!("| {name} | {n} | {base:.2} | {all:.2} | {batched:.2} | {:.3} |", 1.0 / batched);
    }
    Ok(())
}

fn inspect(registry: &Registry, path: &Path, kind: Option<&str>, json: bool) -> Result<()> {
    if path.is_file() && path.extension().is_some_and(|e| e == "rrd") {
        let tree = countertop_record::inspect::entity_tree(path)?;
        if !countertop_record::inspect::has_footer(path)? {
            eprintln!(
                "warning: {}: no stream footer: the recording was cut short (a killed run, or a copy in progress); \
                 what follows is what was written up to there",
                path.display()
            );
        }
        if json {
            println!("{}", serde_json::to_string_pretty(&tree)?);
        } else {
            for (entity, comps) in &tree {
                println!("{entity}  [{}]", comps.iter().cloned().collect::<Vec<_>>().join(", "));
            }
        }
        return Ok(());
    }
    if path.join("results.json").is_file() {
        let text = std::fs::read_to_string(path.join("results.json"))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{}: not JSON", path.join("results.json").display()))?;
        if json {
            println!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            let md = std::fs::read_to_string(path.join("results.md")).unwrap_or_default();
            println!("{md}");
        }
        return Ok(());
    }
    if path.is_dir() {
        let report = dataset::inspect_dataset(registry, path, kind).with_context(|| {
            format!("{}: not a run directory (no results.json), so read as a dataset folder", path.display())
        })?;
        // GMU Kitchens (and `countertop synth` output): the paper's Table 1 too.
        let rows = if report.kind == "gmu_kitchens" { dataset::table1(path)? } else { Vec::new() };
        if json {
            let mut v = serde_json::to_value(&report)?;
            if !rows.is_empty() {
                v["table1"] = serde_json::to_value(&rows)?;
            }
            println!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            print!("{}", dataset::dataset_markdown(&report));
            if !rows.is_empty() {
                println!("\n## Table 1\n\n{}", dataset::table1_markdown(&rows));
            }
        }
        return Ok(());
    }
    bail!("{}: no such file or directory", path.display())
}

#[cfg(test)]
mod tests {
    use super::adjusted_rand_index;

    #[test]
    fn adjusted_rand_index_matches_hand_computed_values() {
        assert_eq!(adjusted_rand_index(&[0, 0, 1, 1], &[5, 5, 7, 7]), 1.0);
        // Contingency of ones: sum 0, row and column sums 2 each, expected 2*2/6.
        assert!((adjusted_rand_index(&[0, 0, 1, 1], &[0, 1, 0, 1]) + 0.5).abs() < 1e-12);
    }
}
