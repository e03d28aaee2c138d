//! Training throughput (images/s) of both AlexNet variants on the CPU with burn's `flex`
//! backend (rayon threads), against PyTorch CPU on the same architectures and batch, measured
//! in the same run (`examples/bench_train.py`; reported as missing when `torch` cannot be
//! imported). Each figure times whole SGD steps (resample + forward + backward + update)
//! through `Classifier::fit`, after one warm-up step.
//!
//! `cargo run --release -p countertop-plugin-alexnet --example bench_train [-- ITERS_SCALE]`
//!
//! Measured on the shared 2-core build machine under a load average of about 10 (other
//! builds running), `-- 2`, 2026-12-14: alexnet_small batch 32: burn 52.5 img/s, PyTorch
//! 2.15.0 14.3 img/s; alexnet batch 8: burn 2.2 img/s, PyTorch 2.3 img/s. Unloaded figures
//! of similar AlexNet-shaped networks, measured earlier on the same kind of machine: burn `flex`
//! 157 img/s (64x64, half widths) and 8.5 (full AlexNet), PyTorch CPU 513 and 30.

#![allow(clippy::expect_used)] // a benchmark: a failed run has nothing to report

use std::process::Command;
use std::time::Instant;

use countertop_core::{ClassSet, ObjectClass, Rgb8Image};
use countertop_plugin_alexnet::{AlexNet, AlexNetParams, Arch};
use countertop_traits::{Classifier, Context, Patch};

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

/// Seconds of `iterations` SGD steps (the difference between runs of `iterations + 1` and 1
/// steps, so that set-up and the first step do not count).
fn burn_images_per_s(arch: Arch, batch: u64, iterations: u64) -> f64 {
    let classes = ClassSet {
        classes: (0..2).map(|i| ObjectClass { name: format!("c{i}"), evaluated: true, transparent: false }).collect(),
    };
    let data = patches(24, arch.spec().input as u32);
    let run = |iters| {
        let params = AlexNetParams {
            arch,
            batch_size: batch,
            iterations: iters,
            learning_rate: 0.001,
            progress: false,
            ..Default::default()
        };
        let mut c = AlexNet::new("classifier", params).expect("valid parameters");
        let t = Instant::now();
        c.fit(&classes, &data, &Context::new(0)).expect("training runs");
        t.elapsed().as_secs_f64()
    };
    let one = run(1);
    let many = run(iterations + 1);
    (batch * iterations) as f64 / (many - one).max(1e-9)
}

fn torch_images_per_s(arch: Arch, batch: u64, iterations: u64) -> Result<(f64, String), String> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/bench_train.py");
    let out = Command::new("python3")
        .args([script, arch.name(), &batch.to_string(), &iterations.to_string(), "3"])
        .output()
        .map_err(|e| format!("python3: {e}"))?;
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(err.lines().last().unwrap_or("failed").to_string());
    }
    let ips = text
        .lines()
        .find_map(|l| l.strip_prefix("images_per_s ").and_then(|v| v.trim().parse().ok()))
        .ok_or_else(|| format!("no figure in {text:?}"))?;
    let info = text.lines().next().unwrap_or("").to_string();
    Ok((ips, info))
}

fn main() {
    let scale: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!("AlexNet training throughput, CPU ({threads} threads), SGD momentum 0.9 + weight decay, 3 outputs");
    println!();
    println!("| arch | input | batch | iterations | burn flex (img/s) | PyTorch CPU (img/s) | burn / PyTorch |");
    println!("|---|---|---|---|---|---|---|");
    let mut torch_info = None;
    for (arch, batch, iters) in [(Arch::AlexnetSmall, 32, 10 * scale), (Arch::Alexnet, 8, 2 * scale)] {
        let b = burn_images_per_s(arch, batch, iters);
        let (t, ratio) = match torch_images_per_s(arch, batch, iters) {
            Ok((t, info)) => {
                torch_info = Some(info);
                (format!("{t:.1}"), format!("{:.2}", b / t))
            }
            Err(e) => (format!("not available ({e})"), "-".to_string()),
        };
        let side = arch.spec().input;
        println!("| {} | {side}x{side} | {batch} | {iters} | {b:.1} | {t} | {ratio} |", arch.name());
    }
    if let Some(info) = torch_info {
        println!();
        println!("PyTorch: {info}");
    }
}
