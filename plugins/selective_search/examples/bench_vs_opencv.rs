//! Selective search, ours against OpenCV's (`cv2.ximgproc.segmentation`, fast mode), on the
//! same images in the same run: time per image, time ratio, number of proposals, and the
//! recall of the ground-truth object boxes at IoU 0.5 and 0.7.
//!
//! ```text
//! pip install opencv-contrib-python-headless
//! cargo run -p countertop-plugin-selective-search --release --example bench_vs_opencv -- \
//!     [--frames 6] [--seed 1] [--scene 0] [--width 640 --height 360] [--budget 3000] \
//!     [--resize-to-height H] [IMAGES...]
//! ```
//!
//! Without image paths, frames of a generated kitchen (countertop-synth, the `small` preset's
//! 640x360) are used, with their ground-truth boxes; with paths (PNG/JPEG), recall is not
//! reported. Both run on one thread (`cv2.setNumThreads(1)`; ours per image is sequential);
//! OpenCV's time covers `setBaseImage`, `switchToSelectiveSearchFast` (its colour
//! conversions) and `process`, ours the whole `selective_search` call. `PYTHON` names the
//! interpreter (default `python3`).

use countertop_core::{Box2, Rgb8Image};
use countertop_plugin_selective_search::opencv::{recall, run_opencv, same_boxes};
use countertop_plugin_selective_search::{SelectiveSearchParams, selective_search};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

struct Args {
    frames: usize,
    seed: u64,
    scene: usize,
    width: u32,
    height: u32,
    budget: u64,
    resize_to_height: Option<u64>,
    images: Vec<PathBuf>,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        frames: 6,
        seed: 1,
        scene: 0,
        width: 640,
        height: 360,
        budget: 3000,
        resize_to_height: None,
        images: Vec::new(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        match arg.as_str() {
            "--frames" => a.frames = value("--frames")?.parse().map_err(|e| format!("--frames: {e}"))?,
            "--seed" => a.seed = value("--seed")?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--scene" => a.scene = value("--scene")?.parse().map_err(|e| format!("--scene: {e}"))?,
            "--width" => a.width = value("--width")?.parse().map_err(|e| format!("--width: {e}"))?,
            "--height" => a.height = value("--height")?.parse().map_err(|e| format!("--height: {e}"))?,
            "--budget" => a.budget = value("--budget")?.parse().map_err(|e| format!("--budget: {e}"))?,
            "--resize-to-height" => {
                a.resize_to_height =
                    Some(value("--resize-to-height")?.parse().map_err(|e| format!("--resize-to-height: {e}"))?)
            }
            "-h" | "--help" => {
                return Err("usage: bench_vs_opencv [--frames N] [--seed S] [--scene K] [--width W --height H] \
                            [--budget B] [--resize-to-height H] [IMAGES...]"
                    .into());
            }
            other if other.starts_with("--") => return Err(format!("unknown option {other}")),
            path => a.images.push(PathBuf::from(path)),
        }
    }
    Ok(a)
}

struct Row {
    name: String,
    ours_s: f64,
    cv_s: f64,
    ours: Vec<Box2>,
    cv: Vec<Box2>,
    gt: Vec<Box2>,
}

fn main() {
    if let Err(e) = run() {
        eprintln!("bench_vs_opencv: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), String> {
    let args = parse_args()?;
    // The images and their ground truth.
    let mut inputs: Vec<(String, Rgb8Image, Vec<Box2>)> = Vec::new();
    if args.images.is_empty() {
        let synth = countertop_synth::scene::generate_scene_with(
            args.scene,
            args.seed.wrapping_add(args.scene as u64),
            args.frames,
            args.width,
            args.height,
            true,
        );
        let scene = countertop_synth::to_scene(&synth);
        let gt = scene.ground_truth.as_ref().map(|g| g.boxes_per_frame.clone()).unwrap_or_default();
        for (f, frame) in scene.frames.iter().enumerate() {
            let images = frame.load().map_err(|e| format!("frame {}: {e}", frame.name))?;
            let boxes = gt.get(f).map(|b| b.iter().map(|g| g.bbox).collect()).unwrap_or_default();
            inputs.push((frame.name.clone(), images.color.clone(), boxes));
        }
    } else {
        for p in &args.images {
            let img = Rgb8Image::read(p).map_err(|e| format!("{}: {e}", p.display()))?;
            inputs.push((p.display().to_string(), img, Vec::new()));
        }
    }
    if inputs.is_empty() {
        return Err("no images".into());
    }
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let images: Vec<&Rgb8Image> = inputs.iter().map(|(_, img, _)| img).collect();
    let run = run_opencv(&python, &images).map_err(|e| format!("OpenCV: {e}"))?;
    let (version, cv) = (run.version, run.per_image);

    let params = SelectiveSearchParams {
        budget_per_frame: args.budget,
        resize_to_height: args.resize_to_height,
        ..Default::default()
    };
    let mut rows = Vec::new();
    for (k, ((name, img, gt), (cv_s, cv_boxes))) in inputs.into_iter().zip(cv).enumerate() {
        let t0 = Instant::now();
        let props = selective_search(&img, &params, args.seed.wrapping_add(k as u64));
        let ours_s = t0.elapsed().as_secs_f64();
        rows.push(Row { name, ours_s, cv_s, ours: props.iter().map(|p| p.bbox).collect(), cv: cv_boxes, gt });
    }

    let (w, h) = rows.first().map_or((0, 0), |_| (args.width, args.height));
    println!(
        "Selective search, fast mode: ours (countertop-plugin-selective-search, budget {}{}) vs OpenCV {} \
         (cv2.ximgproc, all boxes, full resolution); one thread each{}",
        args.budget,
        args.resize_to_height.map_or(String::new(), |h| format!(", resized to height {h}")),
        version,
        if args.images.is_empty() { format!("; synth kitchen {} at {w}x{h}", args.scene) } else { String::new() }
    );
    let _ = std::io::stdout().flush();
    println!(
        "| image | GT | ours s | OpenCV s | ours/OpenCV | ours # | OpenCV # | ours R@0.5 | OpenCV R@0.5 | ours R@0.7 | OpenCV R@0.7 | same boxes |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let show = |r: Option<(usize, usize)>| r.map_or("-".to_string(), |(a, b)| format!("{:.3}", a as f64 / b as f64));
    let mut tot = [0f64; 2];
    let mut counts = [0usize; 2];
    let mut hits = [[0usize; 2]; 2];
    let mut gts = 0usize;
    let mut jaccard = 0f64;
    for r in &rows {
        let (o5, c5) = (recall(&r.ours, &r.gt, 0.5), recall(&r.cv, &r.gt, 0.5));
        let (o7, c7) = (recall(&r.ours, &r.gt, 0.7), recall(&r.cv, &r.gt, 0.7));
        println!(
            "| {} | {} | {:.3} | {:.3} | {:.2} | {} | {} | {} | {} | {} | {} | {:.3} |",
            r.name,
            r.gt.len(),
            r.ours_s,
            r.cv_s,
            r.ours_s / r.cv_s,
            r.ours.len(),
            r.cv.len(),
            show(o5),
            show(c5),
            show(o7),
            show(c7),
            same_boxes(&r.ours, &r.cv)
        );
        jaccard += same_boxes(&r.ours, &r.cv);
        tot[0] += r.ours_s;
        tot[1] += r.cv_s;
        counts[0] += r.ours.len();
        counts[1] += r.cv.len();
        for (i, v) in [o5, o7].iter().enumerate() {
            hits[0][i] += v.map_or(0, |x| x.0);
        }
        for (i, v) in [c5, c7].iter().enumerate() {
            hits[1][i] += v.map_or(0, |x| x.0);
        }
        gts += r.gt.len();
    }
    let n = rows.len() as f64;
    let pooled = |x: usize| if gts == 0 { "-".to_string() } else { format!("{:.3}", x as f64 / gts as f64) };
    println!(
        "| **all {} images** | {} | {:.3} | {:.3} | {:.2} | {:.0} | {:.0} | {} | {} | {} | {} | {:.3} |",
        rows.len(),
        gts,
        tot[0] / n,
        tot[1] / n,
        tot[0] / tot[1],
        counts[0] as f64 / n,
        counts[1] as f64 / n,
        pooled(hits[0][0]),
        pooled(hits[1][0]),
        pooled(hits[0][1]),
        pooled(hits[1][1]),
        jaccard / n
    );
    println!(
        "(time, # and same boxes are means per image; recall is pooled over all ground-truth boxes; same boxes: \
         Jaccard index of the two sets of exact boxes)"
    );
    Ok(())
}
