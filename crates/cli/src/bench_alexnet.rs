//! `countertop bench alexnet`: AlexNet training throughput (images/s) with burn on the CPU
//! (the `flex` backend, whose convolutions, LRN and max pooling the plugin replaces with its own
//! backend extensions, `plugins/alexnet/src/conv.rs`) against PyTorch CPU on the same
//! architecture, batch and thread count, with and without LRN, in one run.
//!
//! Each figure times whole SGD steps (momentum 0.9, weight decay, cross-entropy on 3 outputs),
//! after a warm-up step, the best of three. burn's side trains through `Classifier::fit`
//! (the difference between the best of three runs of `iterations + 1` steps and the best of
//! three of 1 step, after a discarded warm-up run, so that set-up and the first step do not
//! count), which also resamples the patches into each batch;
//! PyTorch's (plugins/alexnet/examples/bench_train.py) steps on one fixed batch tensor, so the
//! ratio does not favour burn. Threads: burn's rayon pool and `torch.set_num_threads`.
//!
//! A second table times scoring (evaluation forward passes and softmax, batches of 64, what a
//! detection stage does): through `Classifier::score` with `scoring = "batched"` (the plugin's
//! own forward pass) and `"burn"` (burn's graph, on `flex` with the same extensions), both
//! including the patches' resampling, against PyTorch's forward under `torch.no_grad()` on one
//! fixed batch tensor.

use crate::peers::{Peer, build_profile, python, run_python};
use anyhow::{Context as _, Result};
use countertop_core::{ClassSet, ObjectClass, Rgb8Image};
use countertop_plugin_alexnet::{AlexNet, AlexNetParams, Arch, Scoring};
use countertop_traits::{Classifier, Context, Patch};
use std::ffi::OsStr;
use std::time::Instant;

/// The PyTorch peer.
const SCRIPT: &str = include_str!("../../../plugins/alexnet/examples/bench_train.py");

/// What to measure.
#[derive(Debug, Clone)]
pub struct AlexnetBenchArgs {
    /// Architectures (`alexnet_small`, `alexnet`).
    pub archs: Vec<String>,
    /// SGD steps timed per figure for `alexnet_small` (a fifth of them for `alexnet`).
    pub iterations: u64,
    /// Thread counts (0 = all cores).
    pub threads: Vec<usize>,
    /// Ours only.
    pub skip_peers: bool,
}

fn patches(n: usize, side: u32) -> Vec<Patch> {
    (0..n)
        .map(|k| {
            let mut img = Rgb8Image::new(side, side);
            for (i, v) in img.data.iter_mut().enumerate() {
                *v = ((i * 7 + k * 31) % 251) as u8;
            }
            Patch { image: img, label: k % 3 }
        })
        .collect()
}

fn burn_images_per_s(arch: Arch, lrn: bool, batch: u64, iterations: u64, threads: usize) -> Result<f64> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().context("a rayon pool")?;
    let classes = ClassSet {
        classes: (0..2).map(|i| ObjectClass { name: format!("c{i}"), evaluated: true, transparent: false }).collect(),
    };
    let data = patches(24, arch.spec().input as u32);
    let run = |iters: u64| -> Result<f64> {
        let params = AlexNetParams {
            arch,
            lrn: Some(lrn),
            batch_size: batch,
            iterations: iters,
            learning_rate: 0.001,
            progress: false,
            ..Default::default()
        };
        let mut c = AlexNet::new("classifier", params)?;
        let t = Instant::now();
        pool.install(|| c.fit(&classes, &data, &Context::new(0)))?;
        Ok(t.elapsed().as_secs_f64())
    };
    // A discarded warm-up run first, then the best of three of each length: a single cold
    // one-step run would be slower than the warm ones it is subtracted from and so inflate
    // whichever figure a process measures first.
    run(1)?;
    let (mut one, mut full) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..3 {
        one = one.min(run(1)?);
        full = full.min(run(iterations + 1)?);
    }
    Ok((batch * iterations) as f64 / (full - one).max(1e-9))
}

/// Images scored per second through `Classifier::score` (best of 3 calls on `batches` batches
/// of 64 patches at the input size, after a warm-up call).
fn burn_scores_per_s(arch: Arch, lrn: bool, scoring: Scoring, batches: u64, threads: usize) -> Result<f64> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().context("a rayon pool")?;
    let classes = ClassSet {
        classes: (0..2).map(|i| ObjectClass { name: format!("c{i}"), evaluated: true, transparent: false }).collect(),
    };
    let side = arch.spec().input as u32;
    let params = AlexNetParams {
        arch,
        lrn: Some(lrn),
        batch_size: 8,
        iterations: 1,
        scoring,
        progress: false,
        ..Default::default()
    };
    let mut c = AlexNet::new("classifier", params)?;
    pool.install(|| c.fit(&classes, &patches(8, side), &Context::new(0)))?;
    let images: Vec<Rgb8Image> = patches((64 * batches) as usize, side).into_iter().map(|p| p.image).collect();
    pool.install(|| c.score(&images[..64]))?;
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        pool.install(|| c.score(&images))?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    Ok(images.len() as f64 / best.max(1e-9))
}

fn torch_images_per_s(arch: Arch, lrn: bool, batch: u64, iterations: u64, threads: usize) -> Peer<(f64, String)> {
    torch_run(arch, lrn, batch, iterations, threads, "train")
}

fn torch_run(arch: Arch, lrn: bool, batch: u64, iterations: u64, threads: usize, mode: &str) -> Peer<(f64, String)> {
    let args: Vec<String> = vec![
        arch.name().into(),
        batch.to_string(),
        iterations.to_string(),
        "3".into(),
        if lrn { "1" } else { "0" }.into(),
        threads.to_string(),
        mode.into(),
    ];
    let args: Vec<&OsStr> = args.iter().map(OsStr::new).collect();
    match run_python(SCRIPT, &args, "torch", Some(threads)) {
        Peer::Ran(out) => {
            let text = String::from_utf8_lossy(&out).to_string();
            match text.lines().find_map(|l| l.strip_prefix("images_per_s ").and_then(|v| v.trim().parse().ok())) {
                Some(v) => Peer::Ran((v, text.lines().next().unwrap_or("").to_string())),
                None => Peer::Failed(format!("no figure in its output {text:?}")),
            }
        }
        Peer::NotInstalled(w) => Peer::NotInstalled(w),
        Peer::Failed(w) => Peer::Failed(w),
        Peer::Skipped => Peer::Skipped,
    }
}

/// Run the bench and print its table.
pub fn bench_alexnet(args: &AlexnetBenchArgs) -> Result<()> {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let mut threads: Vec<usize> = args.threads.iter().map(|&t| if t == 0 { cores } else { t }).collect();
    threads.dedup();
    let archs: Vec<Arch> = args
        .archs
        .iter()
        .map(|a| match a.as_str() {
            "alexnet_small" => Ok(Arch::AlexnetSmall),
            "alexnet" => Ok(Arch::Alexnet),
            other => anyhow::bail!("--archs: {other:?} is not one of alexnet_small, alexnet"),
        })
        .collect::<Result<_>>()?;
    println!(
        "AlexNet training throughput, CPU ({cores} cores), SGD momentum 0.9 + weight decay, 3 outputs, best of 3; {}",
        build_profile()
    );
    println!("Peer: PyTorch CPU ({}), the same architecture, batch and threads, one fixed batch tensor", python());
    println!();
    println!(
        "| arch | LRN | input | batch | threads | steps | burn, flex + extensions (img/s) | PyTorch CPU (img/s) | burn / PyTorch |"
    );
    println!("|---|---|---|---|---|---|---:|---:|---:|");
    let mut info = None;
    for &arch in &archs {
        let (batch, iters) = match arch {
            Arch::AlexnetSmall => (32, args.iterations),
            _ => (8, (args.iterations / 5).max(1)),
        };
        for lrn in [true, false] {
            for &t in &threads {
                let b = burn_images_per_s(arch, lrn, batch, iters, t)?;
                let peer = if args.skip_peers { Peer::Skipped } else { torch_images_per_s(arch, lrn, batch, iters, t) };
                let (p, ratio) = match &peer {
                    Peer::Ran((p, i)) => {
                        info = Some(i.clone());
                        (format!("{p:.1}"), format!("{:.2}x", b / p))
                    }
                    other => (other.describe(), "-".into()),
                };
                let side = arch.spec().input;
                println!(
                    "| {} | {} | {side}x{side} | {batch} | {t} | {iters} | {b:.1} | {p} | {ratio} |",
                    arch.name(),
                    if lrn { "yes" } else { "no" }
                );
            }
        }
    }
    println!();
    println!("Scoring throughput (softmax of an evaluation forward pass, batches of 64), best of 3");
    println!();
    println!(
        "| arch | LRN | threads | ours, batched (img/s) | burn forward, flex + extensions (img/s) | PyTorch CPU no_grad (img/s) | batched / PyTorch | batched / burn |"
    );
    println!("|---|---|---|---:|---:|---:|---:|---:|");
    for &arch in &archs {
        let batches = match arch {
            Arch::AlexnetSmall => args.iterations.max(1),
            _ => (args.iterations / 5).max(1),
        };
        for lrn in [true, false] {
            for &t in &threads {
                let ours = burn_scores_per_s(arch, lrn, Scoring::Batched, batches, t)?;
                let theirs = burn_scores_per_s(arch, lrn, Scoring::Burn, batches, t)?;
                let peer = if args.skip_peers { Peer::Skipped } else { torch_run(arch, lrn, 64, batches, t, "score") };
                let (p, ratio) = match &peer {
                    Peer::Ran((p, i)) => {
                        info = Some(i.clone());
                        (format!("{p:.1}"), format!("{:.2}x", ours / p))
                    }
                    other => (other.describe(), "-".into()),
                };
                println!(
                    "| {} | {} | {t} | {ours:.1} | {theirs:.1} | {p} | {ratio} | {:.2}x |",
                    arch.name(),
                    if lrn { "yes" } else { "no" },
                    ours / theirs
                );
            }
        }
    }
    if let Some(i) = info {
        println!();
        println!("PyTorch: {i}");
    }
    Ok(())
}
