//! `countertop bench rpn`: our region proposal network (burn, `plugins/rpn`) against
//! torchvision's `RegionProposalNetwork` trained on the same data with the same schedule, in
//! one run: training time and recall at equal proposals per image on held-out kitchens.
//!
//! Both sides get the same training images (every `--frame-stride`-th frame with a box of the
//! training kitchens, resized to the input size by our resampler and written as PNG), the
//! same boxes, the same step-by-step schedule (image and mirror per step, [`schedule`]), the
//! same channel mean and pixel scale, the same backbone architecture (the AlexNet plugin's
//! conv layers, He-uniform initialised, the head from N(0, 0.01²)), anchors, matcher
//! thresholds, sampler, loss, SGD settings, NMS and budgets. The peer
//! (plugins/rpn/examples/torchvision_rpn.py) is torchvision's own `AnchorGenerator`,
//! `RPNHead` and `RegionProposalNetwork`; its proposals while training (which its loss does
//! not use) are cut to one so that it does no wasted work. Recall is over the test kitchens'
//! boxes of evaluated classes, each side's best `k` proposals per frame for each `k`.
//! Initial weights differ (each side's own generator), so the figures differ by the spread
//! of one training run.

use crate::peers::{Peer, build_profile, python, run_python};
use anyhow::{Context as _, Result, bail};
use countertop_core::{Box2, Rgb8Image, Scene};
use countertop_plugin_rpn::{RpnParams, Trained, channel_mean, schedule, train, training_images};
use countertop_plugin_selective_search::opencv::recall;
use countertop_traits::{Context, Registry};
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The torchvision peer.
const SCRIPT: &str = include_str!("../../../plugins/rpn/examples/torchvision_rpn.py");

/// Options of `countertop bench rpn`.
#[derive(Debug, Clone)]
pub struct RpnBenchArgs {
    /// `small` kitchens trained on (indices 0 to 8).
    pub train_scenes: Vec<usize>,
    /// `small` kitchens tested on.
    pub test_scenes: Vec<usize>,
    /// Every this many frames of a training kitchen is a training image.
    pub frame_stride: u64,
    /// Every this many frames of a test kitchen is tested.
    pub test_stride: usize,
    /// SGD steps.
    pub iterations: u64,
    /// The network input's short side.
    pub short_side: u32,
    /// Ours only.
    pub skip_peers: bool,
    /// The experiment whose `[experiment] seed` and `[dataset]` are used.
    pub experiment: PathBuf,
}

/// Budgets at which recall is compared.
const BUDGETS: [usize; 4] = [100, 300, 1000, 3000];

fn load_kitchens(registry: &Registry, experiment: &Path, which: &[usize]) -> Result<(Vec<Scene>, u64)> {
    let (plan, _, seed) = crate::bench_proposals::small_kitchens(registry, experiment, which)?;
    let ctx = Context::new(seed);
    let mut out = Vec::new();
    for s in &plan.scenes {
        eprintln!("rendering {} ...", s.name);
        out.push(countertop_runner::stages::dataset::compute(&plan, s, &ctx)?.scene);
    }
    Ok((out, seed))
}

/// The boxes of evaluated classes on frame `f`.
fn evaluated_boxes(scene: &Scene, f: usize) -> Vec<Box2> {
    let Some(gt) = &scene.ground_truth else { return Vec::new() };
    gt.boxes_per_frame
        .get(f)
        .map(|b| {
            b.iter()
                .filter(|g| scene.classes.classes.get(g.class.0 as usize).is_none_or(|c| c.evaluated))
                .map(|g| g.bbox)
                .collect()
        })
        .unwrap_or_default()
}

fn save_png(image: &Rgb8Image, path: &Path) -> Result<()> {
    let buf = image::RgbImage::from_raw(image.width, image.height, image.data.clone())
        .context("an image whose bytes do not match its size")?;
    buf.save(path).with_context(|| format!("{}: cannot write", path.display()))
}

/// Recall at `iou` of the best `k` of each frame's proposals, as (hits, boxes).
fn recall_at(per_frame: &[Vec<Box2>], gts: &[Vec<Box2>], k: usize, iou: f32) -> (usize, usize) {
    per_frame
        .iter()
        .zip(gts)
        .filter_map(|(props, gt)| recall(&props[..props.len().min(k)], gt, iou))
        .fold((0, 0), |(h, a), (dh, da)| (h + dh, a + da))
}

struct PeerOut {
    train_s: f64,
    propose_s: f64,
    final_loss: f64,
    proposals: Vec<Vec<Box2>>,
    versions: String,
}

fn run_peer(dir: &Path) -> Peer<PeerOut> {
    let arg = [dir.as_os_str()];
    let args: Vec<&OsStr> = arg.to_vec();
    match run_python(SCRIPT, &args, "torch torchvision", None) {
        Peer::Ran(_) => {}
        Peer::NotInstalled(w) => return Peer::NotInstalled(w),
        Peer::Failed(w) => return Peer::Failed(w),
        Peer::Skipped => return Peer::Skipped,
    }
    let path = dir.join("out.json");
    let parsed: Result<serde_json::Value> = std::fs::read_to_string(&path)
        .with_context(|| format!("{}: cannot read", path.display()))
        .and_then(|t| serde_json::from_str(&t).context("not JSON"));
    let v = match parsed {
        Ok(v) => v,
        Err(e) => return Peer::Failed(format!("{e:#}")),
    };
    let boxes = |img: &serde_json::Value| -> Vec<Box2> {
        img.as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|b| {
                        let c: Vec<f32> = b.as_array()?.iter().filter_map(|x| x.as_f64().map(|x| x as f32)).collect();
                        (c.len() == 4).then(|| Box2 { min_x: c[0], min_y: c[1], max_x: c[2], max_y: c[3] })
                    })
                    .collect()
            })
            .unwrap_or_default()
    };
    let losses = v["losses"].as_array().cloned().unwrap_or_default();
    let tail: Vec<f64> = losses.iter().rev().take(50).filter_map(serde_json::Value::as_f64).collect();
    Peer::Ran(PeerOut {
        train_s: v["train_seconds"].as_f64().unwrap_or(f64::NAN),
        propose_s: v["propose_seconds"].as_f64().unwrap_or(f64::NAN),
        final_loss: tail.iter().sum::<f64>() / tail.len().max(1) as f64,
        proposals: v["proposals"].as_array().map(|a| a.iter().map(boxes).collect()).unwrap_or_default(),
        versions: v["versions"].as_str().unwrap_or("").to_string(),
    })
}

/// Run the bench and print its table.
pub fn bench_rpn(registry: &Registry, args: &RpnBenchArgs) -> Result<()> {
    // Both sides get the global pool's threads (`--threads`, every core by default).
    let threads = rayon::current_num_threads();
    let (train_scenes, seed) = load_kitchens(registry, &args.experiment, &args.train_scenes)?;
    let (test_scenes, _) = load_kitchens(registry, &args.experiment, &args.test_scenes)?;
    let params = RpnParams {
        iterations: args.iterations,
        short_side: args.short_side,
        frame_stride: args.frame_stride,
        // torchvision drops boxes under 1e-3 pixels.
        min_size: 1e-3,
        progress: true,
        ..RpnParams::default()
    };
    params.validate("bench").map_err(|e| anyhow::anyhow!("{e}"))?;
    let refs: Vec<&Scene> = train_scenes.iter().collect();
    let images = training_images(&refs, &params)?;
    let plan = schedule(images.len(), params.iterations, params.augment, seed);
    let mean = channel_mean(&images);

    // The test frames, at the input size for the peer; their boxes in frame pixels.
    let mut test_frames: Vec<(Rgb8Image, (f32, f32))> = Vec::new();
    let mut gts = Vec::new();
    for s in &test_scenes {
        for f in (0..s.frames.len()).step_by(args.test_stride.max(1)) {
            let gt = evaluated_boxes(s, f);
            if gt.is_empty() {
                continue;
            }
            let color = s.frames[f].load()?.color.clone();
            let (iw, ih, sx, sy) = params.input_size(color.width, color.height);
            let input = if (iw, ih) == (color.width, color.height) { color } else { color.resize_bilinear(iw, ih) };
            test_frames.push((input, (sx, sy)));
            gts.push(gt);
        }
    }
    if test_frames.is_empty() {
        bail!("the test kitchens {:?} have no frame with a box", args.test_scenes);
    }
    eprintln!("ours: {} steps on {} images ...", params.iterations, images.len());
    let t = Instant::now();
    let trained: Trained = train(&images, &params, seed, &Context::new(seed), None)?;
    let our_train_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let ours: Vec<Vec<Box2>> = test_frames
        .iter()
        .map(|(im, _)| Ok(trained.propose(im, &params)?.into_iter().map(|p| p.bbox).collect()))
        .collect::<Result<Vec<_>>>()?;
    let our_propose_s = t.elapsed().as_secs_f64();
    // Back to frame pixels.
    let unscale = |per: Vec<Vec<Box2>>| -> Vec<Vec<Box2>> {
        per.into_iter()
            .zip(&test_frames)
            .map(|(b, (_, (sx, sy)))| {
                b.into_iter()
                    .map(|b| Box2 {
                        min_x: b.min_x / sx,
                        min_y: b.min_y / sy,
                        max_x: b.max_x / sx,
                        max_y: b.max_y / sy,
                    })
                    .collect()
            })
            .collect()
    };
    let ours = unscale(ours);
    let our_loss: f64 = {
        let h = &trained.saved.history;
        let tail: Vec<f64> = h.iter().rev().take(50).map(|s| f64::from(s.loss)).collect();
        tail.iter().sum::<f64>() / tail.len().max(1) as f64
    };

    let peer = if args.skip_peers {
        Peer::Skipped
    } else {
        let dir = tempfile::tempdir().context("a temporary folder")?;
        let mut list = Vec::new();
        for (k, im) in images.iter().enumerate() {
            let file = format!("train_{k:05}.png");
            save_png(&im.image, &dir.path().join(&file))?;
            let boxes: Vec<[f32; 4]> = im.boxes.iter().map(|b| [b.min_x, b.min_y, b.max_x, b.max_y]).collect();
            list.push(serde_json::json!({ "file": file, "boxes": boxes }));
        }
        let mut tests = Vec::new();
        for (k, (im, _)) in test_frames.iter().enumerate() {
            let file = format!("test_{k:05}.png");
            save_png(im, &dir.path().join(&file))?;
            tests.push(file);
        }
        let job = serde_json::json!({
            "params": params, "seed": seed, "threads": threads, "mean": mean, "pixel_scale": params.pixel_scale,
            "images": list, "test": tests, "schedule": plan,
        });
        let path = dir.path().join("job.json");
        std::fs::write(&path, job.to_string()).with_context(|| format!("{}: cannot write", path.display()))?;
        eprintln!("torchvision: {} steps on {} images ...", params.iterations, images.len());
        run_peer(dir.path()).map(|mut p| {
            p.proposals = unscale(std::mem::take(&mut p.proposals));
            p
        })
    };

    let n_boxes: usize = gts.iter().map(Vec::len).sum();
    println!(
        "Region proposal networks, trained on small kitchens {:?} ({} images, {} boxes, every {}th frame), tested on {:?} \
         ({} frames, {} boxes of evaluated classes); {} steps, 1 image each; backbone {}, input short side {} px; \
         {threads} threads each; {}",
        args.train_scenes,
        images.len(),
        images.iter().map(|i| i.boxes.len()).sum::<usize>(),
        args.frame_stride,
        args.test_scenes,
        test_frames.len(),
        n_boxes,
        params.iterations,
        params.backbone.name(),
        params.short_side,
        build_profile()
    );
    println!("Peer: torchvision's RegionProposalNetwork ({}), same data, schedule and settings", python());
    println!();
    let mut header = String::from("| | train (s) | propose (s/frame) | loss, last 50 steps |");
    let mut rule = String::from("|---|---:|---:|---:|");
    for k in BUDGETS {
        header.push_str(&format!(" R@0.5, {k} |"));
        rule.push_str("---:|");
    }
    header.push_str(" R@0.7, 3000 | proposals/frame |");
    rule.push_str("---:|---:|");
    println!("{header}");
    println!("{rule}");
    let row = |name: &str, train_s: f64, prop_s: f64, loss: f64, per: &[Vec<Box2>]| {
        let mut line = format!("| {name} | {train_s:.1} | {:.3} | {loss:.4} |", prop_s / test_frames.len() as f64);
        for k in BUDGETS {
            let (h, a) = recall_at(per, &gts, k, 0.5);
            line.push_str(&format!(" {:.1}% |", 100.0 * h as f64 / a.max(1) as f64));
        }
        let (h, a) = recall_at(per, &gts, 3000, 0.7);
        let mean_n = per.iter().map(Vec::len).sum::<usize>() as f64 / per.len().max(1) as f64;
        line.push_str(&format!(" {:.1}% | {mean_n:.0} |", 100.0 * h as f64 / a.max(1) as f64));
        println!("{line}");
    };
    row("ours (burn flex)", our_train_s, our_propose_s, our_loss, &ours);
    match &peer {
        Peer::Ran(p) => {
            row("torchvision (PyTorch CPU)", p.train_s, p.propose_s, p.final_loss, &p.proposals);
            println!();
            let (a, _) = recall_at(&ours, &gts, 3000, 0.5);
            let (b, _) = recall_at(&p.proposals, &gts, 3000, 0.5);
            println!(
                "Recall at IoU 0.5 with 3000 proposals: ours - torchvision = {:+.1} points; training time ours / torchvision = {:.2}x",
                100.0 * (a as f64 - b as f64) / n_boxes.max(1) as f64,
                our_train_s / p.train_s
            );
            println!("torchvision: {}", p.versions);
        }
        other => println!("| torchvision | {} |", other.describe()),
    }
    Ok(())
}
