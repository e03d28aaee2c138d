//! Behaviour tests of the classifier (kept in the library so that burn is linked once).

use super::*;
use countertop_core::ObjectClass;
use rand::Rng;

fn classes(n: usize) -> ClassSet {
    ClassSet {
        classes: (0..n)
            .map(|i| ObjectClass { name: format!("object_{i}"), evaluated: true, transparent: false })
            .collect(),
    }
}

/// Three visually distinct kinds: red horizontal stripes, green vertical stripes (objects 0
/// and 1) and grey noise (background, label 2), of several sizes.
fn synthetic_patches(per_class: usize, seed: u64) -> Vec<Patch> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for label in 0..3usize {
        for k in 0..per_class {
            let (w, h) = (24 + 8 * (k as u32 % 3), 28 + 6 * (k as u32 % 2));
            let mut img = Rgb8Image::new(w, h);
            for j in 0..h {
                for i in 0..w {
                    let jitter: i32 = rng.random_range(-20..=20);
                    let v = |base: i32| (base + jitter).clamp(0, 255) as u8;
                    let px = match label {
                        0 if (j / 3) % 2 == 0 => [v(220), v(30), v(30)],
                        0 => [v(120), v(20), v(20)],
                        1 if (i / 3) % 2 == 0 => [v(30), v(210), v(40)],
                        1 => [v(20), v(90), v(20)],
                        _ => {
                            let g: u8 = rng.random_range(60..=190);
                            [g, g, g]
                        }
                    };
                    img.put(i, j, px);
                }
            }
            out.push(Patch { image: img, label });
        }
    }
    out
}

fn small(iterations: u64) -> AlexNetParams {
    AlexNetParams {
        arch: Arch::AlexnetSmall,
        iterations,
        batch_size: 12,
        learning_rate: 0.01,
        seed: Some(7),
        progress: false,
        ..AlexNetParams::default()
    }
}

fn weights(m: &AlexNetModel) -> Vec<Vec<f32>> {
    let convs = [&m.conv1, &m.conv2, &m.conv3, &m.conv4, &m.conv5];
    let fcs = [&m.fc6, &m.fc7, &m.fc8];
    let mut out = Vec::new();
    for c in convs {
        out.push(c.weight.val().into_data().try_to_vec::<f32>().unwrap());
        out.push(c.bias.as_ref().unwrap().val().into_data().try_to_vec::<f32>().unwrap());
    }
    for f in fcs {
        out.push(f.weight.val().into_data().try_to_vec::<f32>().unwrap());
        out.push(f.bias.as_ref().unwrap().val().into_data().try_to_vec::<f32>().unwrap());
    }
    out
}

fn ctx() -> Context<'static> {
    Context::new(1)
}

#[test]
fn small_variant_overfits_three_distinct_classes() {
    let patches = synthetic_patches(4, 3);
    let mut c = AlexNet::new("classifier", AlexNetParams { dropout: 0.0, ..small(40) }).unwrap();
    c.fit(&classes(2), &patches, &ctx()).unwrap();
    let images: Vec<Rgb8Image> = patches.iter().map(|p| p.image.clone()).collect();
    let scores = c.score(&images).unwrap();
    assert_eq!(scores.len(), patches.len());
    let mut correct = 0;
    for (s, p) in scores.iter().zip(&patches) {
        assert_eq!(s.len(), 3);
        assert!((s.iter().sum::<f32>() - 1.0).abs() < 1e-4, "probabilities sum to 1: {s:?}");
        let best = s.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap().0;
        correct += usize::from(best == p.label);
    }
    let acc = correct as f64 / patches.len() as f64;
    let h = c.history();
    assert_eq!(h.len(), 40);
    assert_eq!(h[0].iteration, 1);
    assert!(h[39].loss < h[0].loss, "loss fell: {} -> {}", h[0].loss, h[39].loss);
    assert!(acc >= 0.95, "training accuracy {acc}; history tail {:?}", &h[30..]);
}

#[test]
fn same_seed_same_scores_other_seed_other_scores() {
    let patches = synthetic_patches(2, 5);
    let images: Vec<Rgb8Image> = patches.iter().map(|p| p.image.clone()).collect();
    let run = |seed| {
        let mut c = AlexNet::new("classifier", AlexNetParams { seed: Some(seed), augment: true, ..small(3) }).unwrap();
        c.fit(&classes(2), &patches, &ctx()).unwrap();
        c.score(&images).unwrap()
    };
    let a = run(11);
    assert_eq!(a, run(11));
    assert_ne!(a, run(12));
}

#[test]
fn resumed_training_equals_uninterrupted_training() {
    let patches = synthetic_patches(2, 9);
    let dir = tempfile::tempdir().unwrap();
    let params = |iterations, d: &Path| AlexNetParams {
        augment: true,
        checkpoint_dir: Some(d.to_path_buf()),
        checkpoint_every: 4,
        ..small(iterations)
    };
    let resumed_dir = dir.path().join("resumed");
    let mut first = AlexNet::new("classifier", params(4, &resumed_dir)).unwrap();
    first.fit(&classes(2), &patches, &ctx()).unwrap();
    let state: CheckpointState =
        serde_json::from_str(&std::fs::read_to_string(resumed_dir.join("state.json")).unwrap()).unwrap();
    assert_eq!(state.iteration, 4);
    // A fresh classifier (a new process, say) finds the checkpoint and runs iterations 5..8.
    let mut resumed = AlexNet::new("classifier", params(8, &resumed_dir)).unwrap();
    let handle = resumed.history_handle();
    resumed.fit(&classes(2), &patches, &ctx()).unwrap();
    let mut straight = AlexNet::new("classifier", params(8, &dir.path().join("straight"))).unwrap();
    straight.fit(&classes(2), &patches, &ctx()).unwrap();

    assert_eq!(first.resumed_from(), None);
    assert_eq!(resumed.resumed_from(), Some(4), "the second fit resumed from the checkpoint");
    assert_eq!(straight.resumed_from(), None);
    let (wr, ws) = (weights(resumed.model().unwrap()), weights(straight.model().unwrap()));
    assert_eq!(wr, ws, "resumed weights differ from uninterrupted ones");
    let h = handle.lock().unwrap().clone();
    assert_eq!(h.len(), 8);
    assert_eq!(h, straight.history());
    assert_eq!(h[..4], first.history()[..]);
    // The weights did move between iteration 4 and 8.
    assert_ne!(weights(first.model().unwrap()), wr);

    // A checkpoint of other training data is not resumed: training starts over.
    let other = synthetic_patches(2, 10);
    let mut fresh = AlexNet::new("classifier", params(8, &resumed_dir)).unwrap();
    fresh.fit(&classes(2), &other, &ctx()).unwrap();
    assert_eq!(fresh.resumed_from(), None);
    let mut fresh_straight = AlexNet::new("classifier", params(8, &dir.path().join("other"))).unwrap();
    fresh_straight.fit(&classes(2), &other, &ctx()).unwrap();
    assert_eq!(weights(fresh.model().unwrap()), weights(fresh_straight.model().unwrap()));
}

#[test]
fn full_alexnet_forward_and_backward_on_cpu() {
    let device = Device::flex().autodiff();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let outputs = 12;
    let model = AlexNetModel::new(Arch::Alexnet, outputs, &mut rng, &device);
    // 11 classes + background: about 57 M parameters (61 M with 1000 ImageNet classes).
    let n = model.num_params();
    assert!((56_000_000..58_000_000).contains(&n), "{n} parameters");
    let side = 227;
    let x: Vec<f32> = (0..2 * 3 * side * side).map(|i| ((i % 251) as f32 / 251.0) - 0.5).collect();
    let x = Tensor::<4>::from_data(TensorData::new(x, [2, 3, side, side]), &device);
    let logits = model.forward(x, Some((0.5, &mut rng)));
    assert_eq!(logits.dims(), [2, outputs]);
    let targets = Tensor::<1, Int>::from_data(TensorData::new(vec![3i64, 11], [2]), &device);
    let loss = CrossEntropyLossConfig::new().init(&device).forward(logits, targets);
    let grads = loss.backward();
    for (name, g) in [
        ("conv1.weight", model.conv1.weight.val().grad(&grads).map(|g| g.into_data().try_to_vec::<f32>().unwrap())),
        ("conv4.weight", model.conv4.weight.val().grad(&grads).map(|g| g.into_data().try_to_vec::<f32>().unwrap())),
        ("fc8.weight", model.fc8.weight.val().grad(&grads).map(|g| g.into_data().try_to_vec::<f32>().unwrap())),
    ] {
        let g = g.unwrap_or_else(|| panic!("no gradient for {name}"));
        assert!(g.iter().all(|v| v.is_finite()), "{name}: non-finite gradient");
        assert!(g.iter().any(|v| *v != 0.0), "{name}: all-zero gradient");
    }
}

/// Writes a safetensors file holding the small network's tensors in PyTorch layout (linear
/// weights `[out, in]`) with values `f(layer, index)`, and the values in burn's layout.
fn write_safetensors(path: &Path, skip: &[&str]) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let device = Device::flex();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let m = AlexNetModel::new(Arch::AlexnetSmall, 3, &mut rng, &device);
    let shapes: Vec<(String, Vec<usize>)> = model::param_paths()
        .into_iter()
        .zip(weights(&m).iter().zip([
            m.conv1.weight.dims().to_vec(),
            vec![48],
            m.conv2.weight.dims().to_vec(),
            vec![64],
            m.conv3.weight.dims().to_vec(),
            vec![96],
            m.conv4.weight.dims().to_vec(),
            vec![96],
            m.conv5.weight.dims().to_vec(),
            vec![64],
            m.fc6.weight.dims().to_vec(),
            vec![256],
            m.fc7.weight.dims().to_vec(),
            vec![256],
            m.fc8.weight.dims().to_vec(),
            vec![3],
        ]))
        .map(|(name, (_, shape))| (name, shape))
        .collect();
    let mut burn_values = Vec::new();
    let mut bytes: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (li, (name, shape)) in shapes.iter().enumerate() {
        if skip.iter().any(|s| name.starts_with(&format!("{s}."))) {
            continue;
        }
        let n: usize = shape.iter().product();
        let burn: Vec<f32> = (0..n).map(|i| li as f32 + (i % 1000) as f32 * 1e-3).collect();
        let (torch_shape, torch): (Vec<usize>, Vec<f32>) = if name.starts_with("fc") && name.ends_with("weight") {
            // burn [in, out] -> PyTorch [out, in].
            let (d_in, d_out) = (shape[0], shape[1]);
            let mut t = vec![0f32; n];
            for i in 0..d_in {
                for o in 0..d_out {
                    t[o * d_in + i] = burn[i * d_out + o];
                }
            }
            (vec![d_out, d_in], t)
        } else {
            (shape.clone(), burn.clone())
        };
        bytes.push((name.clone(), torch_shape, torch.iter().flat_map(|v| v.to_le_bytes()).collect()));
        burn_values.push((name.clone(), shape.clone(), burn));
    }
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = bytes
        .iter()
        .map(|(n, s, b)| {
            (n.clone(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b).unwrap())
        })
        .collect();
    safetensors::serialize_to_file(views, None, path).unwrap();
    burn_values
}

#[test]
fn pretrained_safetensors_weights_are_loaded() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("small.safetensors");
    let written = write_safetensors(&path, &[]);
    let c = AlexNet::new(
        "classifier",
        AlexNetParams { pretrained: Some(path.clone()), pretrained_skip: vec![], ..small(1) },
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut m = AlexNetModel::new(Arch::AlexnetSmall, 3, &mut rng, &c.device);
    c.load_pretrained(&mut m, &path).unwrap();
    let loaded = weights(&m);
    assert_eq!(loaded.len(), written.len());
    for ((name, _, want), got) in written.iter().zip(&loaded) {
        assert_eq!(got, want, "{name}");
    }

    // Skipping fc8: the file lacks it, the rest loads, fc8 keeps its initialisation.
    let path2 = dir.path().join("no_fc8.safetensors");
    write_safetensors(&path2, &["fc8"]);
    let c2 = AlexNet::new("classifier", AlexNetParams { pretrained: Some(path2.clone()), ..small(1) }).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut m2 = AlexNetModel::new(Arch::AlexnetSmall, 3, &mut rng, &c2.device);
    let before = weights(&m2);
    c2.load_pretrained(&mut m2, &path2).unwrap();
    let after = weights(&m2);
    assert_eq!(after[0], written[0].2);
    assert_eq!(after[14], before[14], "fc8.weight untouched");

    // Asking for fc8 from a file without it is an error naming the tensors.
    let e = c.load_pretrained(&mut m2, &path2).unwrap_err().to_string();
    assert!(e.contains("fc8.weight") && e.contains("no_fc8.safetensors"), "{e}");
}

#[test]
fn score_before_fit_and_bad_input_are_errors() {
    let mut c = AlexNet::new("classifier", small(1)).unwrap();
    let img = Rgb8Image::new(8, 8);
    let e = c.score(std::slice::from_ref(&img)).unwrap_err().to_string();
    assert!(e.contains("before fit"), "{e}");
    let e = c.fit(&classes(2), &[], &ctx()).unwrap_err().to_string();
    assert!(e.contains("no training patches"), "{e}");
    let e = c.fit(&classes(2), &[Patch { image: img.clone(), label: 3 }], &ctx()).unwrap_err().to_string();
    assert!(e.contains("label 3"), "{e}");
    let e = c.fit(&classes(2), &[Patch { image: Rgb8Image::new(0, 4), label: 0 }], &ctx()).unwrap_err().to_string();
    assert!(e.contains("0x4"), "{e}");
}

#[test]
fn invalid_params_are_errors_naming_the_field() {
    let bad = |p: AlexNetParams| AlexNet::new("classifier", p).unwrap_err();
    assert_eq!(bad(AlexNetParams { learning_rate: 0.0, ..small(1) }).field(), "classifier.learning_rate");
    assert_eq!(bad(AlexNetParams { momentum: 1.0, ..small(1) }).field(), "classifier.momentum");
    assert_eq!(bad(AlexNetParams { weight_decay: -1.0, ..small(1) }).field(), "classifier.weight_decay");
    assert_eq!(bad(AlexNetParams { dropout: 1.0, ..small(1) }).field(), "classifier.dropout");
    assert_eq!(bad(AlexNetParams { iterations: 0, ..small(1) }).field(), "classifier.iterations");
    assert_eq!(bad(AlexNetParams { batch_size: 0, ..small(1) }).field(), "classifier.batch_size");
    assert_eq!(bad(AlexNetParams { checkpoint_every: 0, ..small(1) }).field(), "classifier.checkpoint_every");
    assert_eq!(bad(AlexNetParams { device: "tpu".into(), ..small(1) }).field(), "classifier.device");
    assert_eq!(
        bad(AlexNetParams { pretrained_skip: vec!["fc9".into()], ..small(1) }).field(),
        "classifier.pretrained_skip"
    );
    assert_eq!(bad(AlexNetParams { pretrained: Some("w.bin".into()), ..small(1) }).field(), "classifier.pretrained");
    #[cfg(not(feature = "gpu"))]
    assert_eq!(bad(AlexNetParams { device: "cuda".into(), ..small(1) }).field(), "classifier.device");

    // Through the registry: unknown keys and unknown architectures name their field.
    let mut reg = Registry::default();
    register(&mut reg);
    let table = |s: &str| toml::from_str::<toml::Value>(s).unwrap();
    let e = reg.classifiers.build("classifier", &table("kind = \"alexnet\"\nlearning_rat = 0.1")).err().unwrap();
    assert_eq!(e.field(), "classifier.learning_rat");
    let e = reg.classifiers.build("classifier", &table("kind = \"alexnet\"\narch = \"vgg\"")).err().unwrap();
    assert_eq!(e.field(), "classifier.arch");
    let ok =
        reg.classifiers.build("classifier", &table("kind = \"alexnet\"\narch = \"alexnet\"\niterations = 5")).unwrap();
    assert_eq!(ok.plugin.name(), "alexnet");
    assert_eq!(ok.resolved["alexnet"].get("iterations").and_then(toml::Value::as_integer), Some(5));
}

#[test]
fn passes_the_classifier_conformance_suite() {
    let mut r = countertop_traits::Registry::default();
    crate::register(&mut r);
    countertop_traits::conformance::classifier(
        &r,
        "alexnet",
        "arch = \"alexnet_small\"\niterations = 3\nbatch_size = 6\nprogress = false",
        &[("learning_rate = 0.0", "learning_rate"), ("momentum = 1.0", "momentum"), ("arch = \"vgg\"", "arch")],
    );
}

/// PyTorch's forward pass of `layout` (plugins/alexnet/tests/torch_forward.py), and ours on the
/// same weights, read by `load_weights`: the largest difference of the logits, and their size.
fn against_torch(layout: &str, arch: Arch) -> (f32, f32) {
    let dir = tempfile::tempdir().unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/torch_forward.py");
    let o = std::process::Command::new("python3")
        .arg(&script)
        .arg(layout)
        .arg(dir.path())
        .output()
        .expect("python3 runs (scripts/setup.sh installs torch)");
    assert!(
        o.status.success(),
        "{} {layout} (scripts/setup.sh installs torch): {}",
        script.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("meta.json")).unwrap()).unwrap();
    let (side, outputs) = (meta["side"].as_u64().unwrap() as usize, meta["outputs"].as_u64().unwrap() as usize);
    let floats = |name: &str| -> Vec<f32> {
        std::fs::read(dir.path().join(name))
            .unwrap()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    };
    let device = Device::flex();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut model = AlexNetModel::new(arch, outputs, &mut rng, &device);
    let weights = dir.path().join(meta["weights"].as_str().unwrap());
    load_weights(&mut model, &weights, &[]).unwrap_or_else(|e| panic!("{layout}: {e}"));
    let x = Tensor::<4>::from_data(TensorData::new(floats("x.f32"), [2, 3, side, side]), &device);
    let ours: Vec<f32> = model.forward(x, None).into_data().try_to_vec().unwrap();
    let theirs = floats("y.f32");
    assert_eq!(ours.len(), theirs.len());
    let diff = ours.iter().zip(&theirs).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    let size = theirs.iter().map(|v| v.abs()).fold(0.0, f32::max);
    // A file of the other layout's shapes is refused, naming a tensor.
    if layout == "torchvision" {
        let mut other = AlexNetModel::new(Arch::Alexnet, outputs, &mut rng, &device);
        let e = load_weights(&mut other, &weights, &[]).unwrap_err();
        assert!(e.contains("weights.pth") && e.contains("conv1"), "{e}");
    }
    (diff, size)
}

#[test]
fn pretrained_imports_match_pytorchs_forward_pass() {
    // torchvision's state dict (features.N / classifier.N, a .pth) into alexnet_torchvision,
    // and the grouped Caffe layout with LRN (conv1..fc8, a .safetensors) into alexnet.
    for (layout, arch) in [("torchvision", Arch::AlexnetTorchvision), ("caffe", Arch::Alexnet)] {
        let (diff, size) = against_torch(layout, arch);
        eprintln!("{layout}: largest logit {size:.4}, largest difference from PyTorch {diff:.2e}");
        assert!(size > 1e-3, "{layout}: logits too small to compare ({size})");
        assert!(diff <= 1e-4, "{layout}: logits differ from PyTorch's by {diff} (largest {size})");
        // Small logits (PyTorch's initialisation) would pass any absolute bound: relative too.
        assert!(diff <= 1e-4 * size, "{layout}: logits differ from PyTorch's by {diff} of {size}");
    }
}

#[test]
fn lrn_can_be_switched_off_and_a_saved_classifier_keeps_the_setting() {
    let patches = synthetic_patches(2, 5);
    let images: Vec<Rgb8Image> = patches.iter().map(|p| p.image.clone()).collect();
    let fit = |lrn: Option<bool>| {
        let mut c = AlexNet::new("classifier", AlexNetParams { lrn, ..small(2) }).unwrap();
        c.fit(&classes(2), &patches, &ctx()).unwrap();
        c
    };
    let (default, on, off) = (fit(None), fit(Some(true)), fit(Some(false)));
    // alexnet_small has LRN: `lrn = true` is its default; without it the same weights and
    // batches give other scores.
    assert_eq!(default.score(&images).unwrap(), on.score(&images).unwrap());
    let without = off.score(&images).unwrap();
    assert_ne!(without, on.score(&images).unwrap());
    // Saved and loaded by a classifier built with the same parameters: the same scores.
    let dir = tempfile::tempdir().unwrap();
    off.save(dir.path()).unwrap();
    let mut back = AlexNet::new("classifier", AlexNetParams { lrn: Some(false), ..small(2) }).unwrap();
    back.load(&classes(2), dir.path()).unwrap();
    assert_eq!(back.score(&images).unwrap(), without);
}

#[test]
fn batched_scoring_gives_burns_scores_and_a_loaded_classifier_scores_alike() {
    let patches = synthetic_patches(6, 9);
    let images: Vec<Rgb8Image> = patches.iter().map(|p| p.image.clone()).collect();
    let mut burn = AlexNet::new("classifier", AlexNetParams { scoring: Scoring::Burn, ..small(30) }).unwrap();
    burn.fit(&classes(2), &patches, &ctx()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    burn.save(dir.path()).unwrap();
    let mut batched = AlexNet::new("classifier", small(30)).unwrap();
    batched.load(&classes(2), dir.path()).unwrap();
    let (want, got) = (burn.score(&images).unwrap(), batched.score(&images).unwrap());
    assert_eq!(want.len(), images.len());
    // Trained probabilities, not a uniform 1/3: the comparison says something.
    assert!(want.iter().any(|p| p.iter().any(|v| *v > 0.5)), "{want:?}");
    for (w, g) in want.iter().zip(&got) {
        assert_eq!(w.len(), 3);
        for (a, b) in w.iter().zip(g) {
            assert!((a - b).abs() < 1e-5, "burn {w:?} against batched {g:?}");
        }
    }
    // The parameter is checked like any other.
    let bad: Result<AlexNetParams, _> = toml::from_str("scoring = \"fast\"");
    assert!(bad.is_err());
}
