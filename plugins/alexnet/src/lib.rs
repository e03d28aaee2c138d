//! `kind = "alexnet"`: a convolutional classifier of image patches, trained with burn.
//!
//! Three architectures (`arch`): the full AlexNet of Krizhevsky et al. (2012), 227x227 input,
//! as the paper's CNN baselines use; `alexnet_small`, the same layer types at 64x64 with
//! fewer channels, which trains on a CPU in minutes; and `alexnet_torchvision`, torchvision's
//! ungrouped variant without LRN at 224x224, whose ImageNet weights researchers have on disk
//! (see [`Arch`]).
//!
//! Training: patches are resampled bilinearly to the input size, the per-channel mean of the
//! training patches is subtracted and the result multiplied by `pixel_scale`; batches are
//! **class-balanced** (each slot draws a label uniformly among the labels present, then a
//! patch of that label, see [`data::BalancedSampler`]); optional augmentation takes a random
//! 7/8 crop and a random mirror. Loss: softmax cross-entropy. Optimiser: SGD with momentum
//! (no dampening, as Caffe and PyTorch) and L2 weight decay, constant learning rate.
//! Scores are the softmax probabilities, last = background.
//!
//! Every random choice (initial weights, batches, crops, dropout masks) comes from ChaCha8
//! generators seeded from the stage's `Context.seed` (mixed with `seed` when given): stream 0
//! for the initial weights, stream `1 + i` for iteration `i`, so a run resumed from a
//! checkpoint draws exactly what the uninterrupted run draws.
//!
//! Checkpoints (`checkpoint_dir`, every `checkpoint_every` iterations and at the end):
//! `model.bpk` (burnpack), `optim.bpk` (the momentum buffers), `state.json` (iteration,
//! fingerprint, mean, history). `fit` resumes from a checkpoint whose fingerprint matches
//! (architecture, every training parameter except `iterations`/`checkpoint_*`/`progress`,
//! the classes and a hash of the patches and labels); any other checkpoint there is
//! overwritten.
//!
//! Pretrained weights (`pretrained`, [`load_weights`]): a `.safetensors` or PyTorch
//! `.pt`/`.pth` file with tensors named `conv1.weight`, `conv1.bias`, ..., `fc8.bias` (Caffe's
//! `bvlc_alexnet` converted, for `arch = "alexnet"`) or torchvision's `features.0.weight` ...
//! `classifier.6.bias` (for `arch = "alexnet_torchvision"`) in PyTorch layout (linear
//! weights `[out, in]`, transposed on load by burn-store's `PyTorchToBurnAdapter`); the layers
//! in `pretrained_skip` (default `["fc8"]`, whose size depends on the classes) keep their
//! random initialisation.
//!
//! Backends: burn's `flex` CPU backend with rayon threads (the default); with the cargo
//! feature `gpu`, `device = "cuda"` trains on CUDA device 0.

pub mod checkpoint;
pub mod conv;
pub mod data;
pub mod infer;
pub mod model;
mod scratch;
mod tiled;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use burn::module::Module;
use burn::nn::loss::CrossEntropyLossConfig;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::momentum::MomentumConfig;
use burn::optim::{GradientsParams, SgdConfig};
use burn::tensor::activation::softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};
use burn_store::{ModuleSnapshot, PyTorchToBurnAdapter, PytorchStore, SafetensorsStore};
use countertop_core::{ClassSet, Rgb8Image};
use countertop_traits::{Classifier, ConfigError, Context, LogItem, Patch, PluginError, Registry, check, factory};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use model::{AlexNetFeatures, AlexNetModel, Arch, ArchSpec};

const NAME: &str = "alexnet";

/// Parameters of `kind = "alexnet"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlexNetParams {
    /// `"alexnet"` (full, 227x227) or `"alexnet_small"` (64x64, narrow).
    #[serde(default = "d_arch")]
    pub arch: Arch,
    /// LRN after conv1 and conv2: the architecture's own when absent (`alexnet` and
    /// `alexnet_small` have it, `alexnet_torchvision` does not).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lrn: Option<bool>,
    /// SGD learning rate, constant (> 0). The paper fine-tunes with 0.0001.
    #[serde(default = "d_learning_rate")]
    pub learning_rate: f64,
    /// SGD momentum in [0, 1).
    #[serde(default = "d_momentum")]
    pub momentum: f64,
    /// L2 weight decay (>= 0), added to the gradient as `weight_decay * w`.
    #[serde(default = "d_weight_decay")]
    pub weight_decay: f64,
    /// Training iterations (SGD steps, >= 1).
    #[serde(default = "d_iterations")]
    pub iterations: u64,
    /// Patches per batch (>= 1).
    #[serde(default = "d_batch_size")]
    pub batch_size: u64,
    /// Dropout probability of fc6 and fc7 in [0, 1).
    #[serde(default = "d_dropout")]
    pub dropout: f64,
    /// Random 7/8 crops and mirrors of the training patches.
    #[serde(default)]
    pub augment: bool,
    /// Input = (pixel - mean) * `pixel_scale` (> 0); 1/255 by default, 1.0 for Caffe weights.
    #[serde(default = "d_pixel_scale")]
    pub pixel_scale: f64,
    /// Mixed with the stage's `Context.seed` for every random choice (as `hmp_svm`'s `seed`);
    /// the stage's seed alone when absent. The runner gives each fold and each replicate of a
    /// baseline its own stage seed, so a fixed `seed` here still gives them different draws.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Where checkpoints are written and resumed from; none when absent.
    #[serde(default)]
    pub checkpoint_dir: Option<PathBuf>,
    /// Write a checkpoint every this many iterations (>= 1), and at the end.
    #[serde(default = "d_checkpoint_every")]
    pub checkpoint_every: u64,
    /// Initial weights from a `.safetensors` / `.pt` / `.pth` file (see the crate docs).
    #[serde(default)]
    pub pretrained: Option<PathBuf>,
    /// Layers not taken from `pretrained` (names `conv1`..`conv5`, `fc6`..`fc8`).
    #[serde(default = "d_pretrained_skip")]
    pub pretrained_skip: Vec<String>,
    /// `"cpu"` (burn flex backend, multi-threaded) or `"cuda"` (needs the `gpu` feature).
    #[serde(default = "d_device")]
    pub device: String,
    /// How `score` runs on the CPU: `"batched"`, our forward pass with one GEMM per layer over
    /// the whole batch ([`infer`]), or `"burn"`, the network's own forward pass on `flex` (the
    /// training graph's, through [`conv`]'s extensions). The same numbers to float rounding; on
    /// `"cuda"` burn always scores.
    #[serde(default)]
    pub scoring: Scoring,
    /// Draw a progress bar (loss and accuracy) on stderr while training.
    #[serde(default = "d_progress")]
    pub progress: bool,
}

/// See [`AlexNetParams::scoring`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scoring {
    /// [`infer::Forward`].
    #[default]
    Batched,
    /// burn's forward pass.
    Burn,
}

fn d_arch() -> Arch {
    Arch::AlexnetSmall
}
fn d_learning_rate() -> f64 {
    0.01
}
fn d_momentum() -> f64 {
    0.9
}
fn d_weight_decay() -> f64 {
    0.0005
}
fn d_iterations() -> u64 {
    2000
}
fn d_batch_size() -> u64 {
    64
}
fn d_dropout() -> f64 {
    0.5
}
fn d_pixel_scale() -> f64 {
    1.0 / 255.0
}
fn d_checkpoint_every() -> u64 {
    500
}
fn d_pretrained_skip() -> Vec<String> {
    vec!["fc8".to_string()]
}
fn d_device() -> String {
    "cpu".to_string()
}
fn d_progress() -> bool {
    true
}

impl Default for AlexNetParams {
    fn default() -> Self {
        Self {
            arch: d_arch(),
            lrn: None,
            learning_rate: d_learning_rate(),
            momentum: d_momentum(),
            weight_decay: d_weight_decay(),
            iterations: d_iterations(),
            batch_size: d_batch_size(),
            dropout: d_dropout(),
            augment: false,
            pixel_scale: d_pixel_scale(),
            seed: None,
            checkpoint_dir: None,
            checkpoint_every: d_checkpoint_every(),
            pretrained: None,
            pretrained_skip: d_pretrained_skip(),
            device: d_device(),
            scoring: Scoring::default(),
            progress: d_progress(),
        }
    }
}

/// One training iteration's figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainStep {
    /// Iteration number, 1-based (the step just taken).
    pub iteration: u64,
    /// Mean cross-entropy of the batch (before the step).
    pub loss: f32,
    /// Fraction of the batch classified correctly (before the step, with dropout).
    pub accuracy: f32,
}

/// The training history, shared: the handle stays valid after the classifier is boxed.
pub type History = Arc<Mutex<Vec<TrainStep>>>;

/// What the trained classifier keeps.
#[derive(Debug)]
struct Trained {
    model: AlexNetModel,
    mean: [f32; 3],
    outputs: usize,
    /// The weights copied out for scoring on the CPU ([`infer`]), on the first `score`.
    forward: std::sync::OnceLock<Result<infer::Forward, String>>,
}

impl Trained {
    fn new(model: AlexNetModel, mean: [f32; 3], outputs: usize) -> Self {
        Self { model, mean, outputs, forward: std::sync::OnceLock::new() }
    }
}

/// The AlexNet classifier.
#[derive(Debug)]
pub struct AlexNet {
    params: AlexNetParams,
    device: Device,
    trained: Option<Trained>,
    history: History,
    resumed_from: Option<u64>,
}

/// What `classifier.json` of a saved classifier holds (the weights are beside it).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct SavedClassifier {
    arch: Arch,
    outputs: usize,
    /// The per-channel input mean (f32 values widened, so they read back exactly).
    mean: [f64; 3],
    history: Vec<TrainStep>,
}

/// What `state.json` of a checkpoint holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct CheckpointState {
    fingerprint: String,
    iteration: u64,
    mean: [f32; 3],
    history: Vec<TrainStep>,
}

fn invalid(field: String, value: impl std::fmt::Display, expected: &str) -> ConfigError {
    ConfigError::Invalid { field, value: value.to_string(), expected: expected.to_string() }
}

fn layer_names() -> [&'static str; 8] {
    ["conv1", "conv2", "conv3", "conv4", "conv5", "fc6", "fc7", "fc8"]
}

impl AlexNet {
    /// Check parameters and build. `section` is the config path (`"classifier"`) for errors.
    pub fn new(section: &str, params: AlexNetParams) -> Result<Self, ConfigError> {
        let f = |k: &str| format!("{section}.{k}");
        check::positive(&f("learning_rate"), params.learning_rate)?;
        if !(0.0..1.0).contains(&params.momentum) {
            return Err(invalid(f("momentum"), params.momentum, "a number in [0, 1)"));
        }
        if !(params.weight_decay >= 0.0 && params.weight_decay.is_finite()) {
            return Err(invalid(f("weight_decay"), params.weight_decay, "a finite number >= 0"));
        }
        if !(0.0..1.0).contains(&params.dropout) {
            return Err(invalid(f("dropout"), params.dropout, "a probability in [0, 1)"));
        }
        check::positive(&f("pixel_scale"), params.pixel_scale)?;
        check::count(&f("iterations"), params.iterations, 1, 1_000_000_000)?;
        check::count(&f("batch_size"), params.batch_size, 1, 65_536)?;
        check::count(&f("checkpoint_every"), params.checkpoint_every, 1, 1_000_000_000)?;
        for s in &params.pretrained_skip {
            if !layer_names().contains(&s.as_str()) {
                return Err(invalid(
                    f("pretrained_skip"),
                    format!("\"{s}\""),
                    "layer names among conv1..conv5, fc6, fc7, fc8",
                ));
            }
        }
        if let Some(p) = &params.pretrained {
            let ext = p.extension().and_then(|e| e.to_str()).unwrap_or("");
            if !matches!(ext, "safetensors" | "pt" | "pth") {
                return Err(invalid(f("pretrained"), p.display(), "a .safetensors, .pt or .pth file"));
            }
        }
        let device = match params.device.as_str() {
            "cpu" => Device::flex().autodiff(),
            #[cfg(feature = "gpu")]
            "cuda" => Device::cuda(0).autodiff(),
            #[cfg(not(feature = "gpu"))]
            "cuda" => {
                return Err(invalid(
                    f("device"),
                    "\"cuda\"",
                    "\"cpu\" (this build lacks the `gpu` feature of countertop-plugin-alexnet)",
                ));
            }
            other => return Err(invalid(f("device"), format!("\"{other}\""), "\"cpu\" or \"cuda\"")),
        };
        Ok(Self { params, device, trained: None, history: Arc::default(), resumed_from: None })
    }

    /// The parameters.
    pub fn params(&self) -> &AlexNetParams {
        &self.params
    }

    /// The loss and accuracy of every iteration of the last `fit` (including the iterations a
    /// resumed checkpoint had done).
    pub fn history(&self) -> Vec<TrainStep> {
        self.history.lock().map(|h| h.clone()).unwrap_or_default()
    }

    /// A shared handle on the history, to keep before the classifier is boxed as a
    /// `dyn Classifier` (it is filled during `fit`).
    pub fn history_handle(&self) -> History {
        Arc::clone(&self.history)
    }

    /// The iteration the last `fit` resumed from (a matching checkpoint in `checkpoint_dir`),
    /// `None` when it trained from the start.
    pub fn resumed_from(&self) -> Option<u64> {
        self.resumed_from
    }

    /// The trained network (on the training device), if `fit` has run.
    pub fn model(&self) -> Option<&AlexNetModel> {
        self.trained.as_ref().map(|t| &t.model)
    }

    fn err(&self, message: impl Into<String>) -> PluginError {
        PluginError::bad_input(NAME, message)
    }

    fn ext(&self, message: impl Into<String>) -> PluginError {
        PluginError::External { plugin: NAME.to_string(), message: message.into() }
    }

    /// The fingerprint a checkpoint must carry to be resumed.
    fn fingerprint(&self, classes: &ClassSet, patches: &[Patch], seed: u64) -> String {
        let p = &self.params;
        let mut h = data::Fnv::default();
        let key = serde_json::json!({
            "arch": p.arch, "lrn": p.lrn, "learning_rate": p.learning_rate, "momentum": p.momentum,
            "weight_decay": p.weight_decay, "batch_size": p.batch_size, "dropout": p.dropout,
            "augment": p.augment, "pixel_scale": p.pixel_scale, "seed": seed,
            "pretrained": p.pretrained, "pretrained_skip": p.pretrained_skip,
            "classes": classes.classes.iter().map(|c| c.name.clone()).collect::<Vec<_>>(),
        });
        h.write(key.to_string().as_bytes());
        for patch in patches {
            h.write(&(patch.label as u64).to_le_bytes());
            h.write(&patch.image.width.to_le_bytes());
            h.write(&patch.image.height.to_le_bytes());
            h.write(&patch.image.data);
        }
        format!("{:016x}", h.finish())
    }

    /// A fresh network of `arch`, with LRN as `lrn` says.
    fn network(&self, arch: Arch, outputs: usize, rng: &mut ChaCha8Rng, device: &Device) -> AlexNetModel {
        let m = AlexNetModel::new(arch, outputs, rng, device);
        match self.params.lrn {
            Some(on) => m.with_lrn(on),
            None => m,
        }
    }

    fn load_pretrained(&self, model: &mut AlexNetModel, path: &Path) -> Result<(), PluginError> {
        load_weights(model, path, &self.params.pretrained_skip).map_err(|e| self.ext(e))
    }

    /// A batch tensor `[n, 3, side, side]` of `images`, with a window per image.
    /// Images `[n, 3, side, side]`, resampled from their windows and normalised.
    fn batch_values(&self, images: &[(&Rgb8Image, data::Window)], mean: [f32; 3]) -> Vec<f32> {
        let side = self.params.arch.spec().input;
        let plane = 3 * side * side;
        let mut buf = vec![0f32; images.len() * plane];
        let scale = self.params.pixel_scale as f32;
        buf.par_chunks_mut(plane).zip(images.par_iter()).for_each(|(out, (img, w))| {
            data::sample_into(img, *w, side, mean, scale, out);
        });
        buf
    }

    fn batch_tensor(&self, images: &[(&Rgb8Image, data::Window)], mean: [f32; 3], device: &Device) -> Tensor<4> {
        let side = self.params.arch.spec().input;
        Tensor::<4>::from_data(TensorData::new(self.batch_values(images, mean), [images.len(), 3, side, side]), device)
    }
}

fn check_image(plugin: &AlexNet, img: &Rgb8Image, what: &str) -> Result<(), PluginError> {
    if img.width == 0 || img.height == 0 || img.data.len() != img.width as usize * img.height as usize * 3 {
        return Err(plugin.err(format!(
            "{what} is {}x{} with {} bytes: expected a non-empty RGB image of width*height*3 bytes",
            img.width,
            img.height,
            img.data.len()
        )));
    }
    Ok(())
}

impl Classifier for AlexNet {
    fn name(&self) -> &str {
        NAME
    }

    fn fit(&mut self, classes: &ClassSet, patches: &[Patch], ctx: &Context) -> Result<(), PluginError> {
        let outputs = classes.classes.len() + 1;
        if patches.is_empty() {
            return Err(self.err("no training patches"));
        }
        for (i, p) in patches.iter().enumerate() {
            if p.label >= outputs {
                return Err(self.err(format!(
                    "patch {i} has label {}: expected 0..={} ({} classes, the last label is background)",
                    p.label,
                    outputs - 1,
                    outputs - 1
                )));
            }
            check_image(self, &p.image, &format!("training patch {i}"))?;
        }
        let p = self.params.clone();
        let seed = p.seed.map_or(ctx.seed, |s| ctx.mixed(s));
        let device = self.device.clone();
        let mean = data::channel_mean(patches.iter().map(|p| &p.image));
        let fingerprint = self.fingerprint(classes, patches, seed);

        let mut init_rng = ChaCha8Rng::seed_from_u64(seed);
        let mut model = self.network(p.arch, outputs, &mut init_rng, &device);
        let mut optim = SgdConfig::new()
            .with_momentum(Some(MomentumConfig::new().with_momentum(p.momentum).with_dampening(0.0)))
            .with_weight_decay((p.weight_decay > 0.0).then(|| WeightDecayConfig::new(p.weight_decay as f32)))
            .init();
        let mut start = 0u64;
        let mut history = Vec::new();
        let mut resumed_mean = None;
        // Checkpoints go where the configuration says, else into the stage's work folder (the
        // stage cache's), so that a killed training resumes when the run is started again.
        let checkpoint_dir = p.checkpoint_dir.clone().or_else(|| ctx.work_dir.map(|d| d.join("checkpoints")));
        if let Some(dir) = &checkpoint_dir {
            let (m, o, state) = checkpoint::load(dir, model, optim, |s: &CheckpointState| s.fingerprint == fingerprint)
                .map_err(|e| self.ext(e))?;
            model = m;
            optim = o;
            if let Some(state) = state {
                start = state.iteration.min(p.iterations);
                history = state.history;
                history.truncate(start as usize);
                resumed_mean = Some(state.mean);
            }
        }
        let mean = resumed_mean.unwrap_or(mean);
        self.resumed_from = resumed_mean.map(|_| start);
        // The curve of a resumed training starts with what the checkpoint had done.
        for step in &history {
            ctx.log(LogItem::TrainingStep { step: step.iteration, loss: step.loss, accuracy: step.accuracy })?;
        }
        if start == 0
            && let Some(path) = &p.pretrained
        {
            self.load_pretrained(&mut model, path)?;
        }

        let sampler = data::BalancedSampler::new(&patches.iter().map(|p| p.label).collect::<Vec<_>>(), outputs);
        let loss_fn = CrossEntropyLossConfig::new().init(&device);
        let bar = if p.progress { ProgressBar::new(p.iterations) } else { ProgressBar::hidden() };
        if let Ok(style) = ProgressStyle::with_template("alexnet {bar:30} {pos}/{len} {msg} [{elapsed} < {eta}]") {
            bar.set_style(style);
        }
        bar.set_position(start);
        for it in start..p.iterations {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(1 + it);
            let idx = sampler.batch(p.batch_size as usize, &mut rng);
            let items: Vec<(&Rgb8Image, data::Window)> = idx
                .iter()
                .map(|&i| {
                    let img = &patches[i].image;
                    let w = if p.augment { data::random_window(img, &mut rng) } else { data::Window::full(img) };
                    (img, w)
                })
                .collect();
            let x = self.batch_tensor(&items, mean, &device);
            let labels: Vec<i64> = idx.iter().map(|&i| patches[i].label as i64).collect();
            let targets = Tensor::<1, Int>::from_data(TensorData::new(labels.clone(), [labels.len()]), &device);
            let logits = model.forward(x, Some((p.dropout, &mut rng)));
            let pred: Vec<i64> = logits.clone().argmax(1).into_data_as::<i64>().try_to_vec().unwrap_or_default();
            let correct = pred.iter().zip(&labels).filter(|(a, b)| a == b).count();
            let loss = loss_fn.forward(logits, targets);
            let loss_value: f32 = loss.clone().into_scalar::<f32>();
            if !loss_value.is_finite() {
                bar.abandon();
                return Err(self.err(format!(
                    "training diverged at iteration {}: loss {loss_value} (lower learning_rate, now {})",
                    it + 1,
                    p.learning_rate
                )));
            }
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(p.learning_rate, model, grads);
            let step =
                TrainStep { iteration: it + 1, loss: loss_value, accuracy: correct as f32 / labels.len() as f32 };
            history.push(step);
            ctx.log(LogItem::TrainingStep { step: step.iteration, loss: step.loss, accuracy: step.accuracy })?;
            bar.set_message(format!("loss {:.4} acc {:.3}", step.loss, step.accuracy));
            bar.inc(1);
            if let Some(dir) = &checkpoint_dir
                && ((it + 1) % p.checkpoint_every == 0 || it + 1 == p.iterations)
            {
                let state = CheckpointState {
                    fingerprint: fingerprint.clone(),
                    iteration: it + 1,
                    mean,
                    history: history.clone(),
                };
                checkpoint::save(dir, &model, &optim, &state).map_err(|e| self.ext(e))?;
            }
        }
        bar.finish();
        if let Ok(mut h) = self.history.lock() {
            *h = history;
        }
        self.trained = Some(Trained::new(model, mean, outputs));
        Ok(())
    }

    fn can_save(&self) -> bool {
        true
    }

    /// `model.safetensors` (the weights, burn-store's PyTorch-style names such as
    /// `conv1.weight`) and `classifier.json` (architecture, outputs, the input mean, the
    /// training curve).
    fn save(&self, dir: &Path) -> Result<(), PluginError> {
        let t = self.trained.as_ref().ok_or_else(|| self.err("save called before fit: train the classifier first"))?;
        let path = dir.join("model.safetensors");
        let mut store = SafetensorsStore::from_file(&path).metadata("arch", self.params.arch.name()).overwrite(true);
        t.model.save_into(&mut store).map_err(|e| self.ext(format!("cannot write {}: {e}", path.display())))?;
        let saved = SavedClassifier {
            arch: self.params.arch,
            outputs: t.outputs,
            mean: t.mean.map(f64::from),
            history: self.history(),
        };
        let json = serde_json::to_string_pretty(&saved).map_err(|e| self.ext(e.to_string()))?;
        let path = dir.join("classifier.json");
        std::fs::write(&path, json).map_err(|e| self.ext(format!("cannot write {}: {e}", path.display())))
    }

    fn load(&mut self, classes: &ClassSet, dir: &Path) -> Result<(), PluginError> {
        let path = dir.join("classifier.json");
        let text =
            std::fs::read_to_string(&path).map_err(|e| self.ext(format!("cannot read {}: {e}", path.display())))?;
        let saved: SavedClassifier = serde_json::from_str(&text)
            .map_err(|e| self.ext(format!("{}: not a saved classifier: {e}", path.display())))?;
        let outputs = classes.classes.len() + 1;
        if saved.arch != self.params.arch || saved.outputs != outputs {
            return Err(self.ext(format!(
                "{}: a {} with {} outputs, expected a {} with {outputs} ({} classes and background)",
                path.display(),
                saved.arch.name(),
                saved.outputs,
                self.params.arch.name(),
                outputs - 1
            )));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut model = self.network(saved.arch, outputs, &mut rng, &self.device);
        let path = dir.join("model.safetensors");
        let mut store = SafetensorsStore::from_file(&path);
        let result =
            model.load_from(&mut store).map_err(|e| self.ext(format!("cannot read {}: {e}", path.display())))?;
        if !result.errors.is_empty() || !result.missing.is_empty() {
            return Err(self.ext(format!(
                "{}: errors {:?}, missing tensors {:?}",
                path.display(),
                result.errors.iter().map(|e| e.to_string()).collect::<Vec<_>>(),
                result.missing
            )));
        }
        if let Ok(mut h) = self.history.lock() {
            *h = saved.history;
        }
        self.trained = Some(Trained::new(model, saved.mean.map(|v| v as f32), outputs));
        Ok(())
    }

    fn score(&self, patches: &[Rgb8Image]) -> Result<Vec<Vec<f32>>, PluginError> {
        let Some(t) = &self.trained else {
            return Err(self.err("score called before fit: train the classifier first"));
        };
        for (i, img) in patches.iter().enumerate() {
            check_image(self, img, &format!("patch {i}"))?;
        }
        let mut out = Vec::with_capacity(patches.len());
        fn window(chunk: &[Rgb8Image]) -> Vec<(&Rgb8Image, data::Window)> {
            chunk.iter().map(|img| (img, data::Window::full(img))).collect()
        }
        if self.params.device == "cpu" && self.params.scoring == Scoring::Batched {
            // On the CPU: our batched forward pass (see `infer`), burn's numbers to float rounding.
            let forward = t
                .forward
                .get_or_init(|| infer::Forward::new(&t.model, self.params.arch.spec().input))
                .as_ref()
                .map_err(|e| self.ext(e.clone()))?;
            for chunk in patches.chunks(forward.batch()) {
                out.extend(forward.probabilities(&self.batch_values(&window(chunk), t.mean), chunk.len()));
            }
            return Ok(out);
        }
        let model = t.model.valid();
        let device = self.device.clone().inner();
        for chunk in patches.chunks(64) {
            let x = self.batch_tensor(&window(chunk), t.mean, &device);
            let probs = softmax(model.forward(x, None), 1);
            let v: Vec<f32> = probs
                .into_data()
                .try_to_vec()
                .map_err(|e| self.ext(format!("cannot read the scores back from the device: {e:?}")))?;
            out.extend(v.chunks(t.outputs).map(<[f32]>::to_vec));
        }
        Ok(out)
    }
}

/// Read pretrained weights from `path` (`.safetensors`, or PyTorch `.pt`/`.pth`) into `model`:
/// tensors named as Caffe's `bvlc_alexnet` (`conv1.weight` ... `fc8.bias`) or as torchvision's
/// state dict (`features.0.weight` ... `classifier.6.bias`, renamed by
/// [`model::TORCHVISION_NAMES`]), in PyTorch layout (linear weights `[out, in]`, transposed on
/// load). Layers named in `skip` (`fc8`, say) keep their values. Every other tensor must be
/// there with the model's shape; the error names the file and what is missing or wrong.
pub fn load_weights(model: &mut AlexNetModel, path: &Path, skip: &[String]) -> Result<(), String> {
    let keep: Vec<String> =
        model::param_paths().into_iter().filter(|p| !skip.iter().any(|s| p.starts_with(&format!("{s}.")))).collect();
    load_weights_into(model, path, &keep)
}

/// Read the tensors `keep` (our names, `conv1.weight` ...) of a pretrained file into any
/// module named as AlexNet's layers ([`AlexNetModel`], [`model::AlexNetFeatures`]), as
/// [`load_weights`] describes; every name in `keep` must be found.
pub fn load_weights_into<M: ModuleSnapshot>(model: &mut M, path: &Path, keep: &[String]) -> Result<(), String> {
    let keep = keep.to_vec();
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let result = if ext == "safetensors" {
        let mut store = SafetensorsStore::from_file(path);
        for (from, to) in model::TORCHVISION_NAMES {
            store = store.with_key_remapping(from, to);
        }
        let mut store = store.with_from_adapter(PyTorchToBurnAdapter).with_full_paths(keep.clone()).allow_partial(true);
        model.load_from(&mut store).map_err(|e| format!("cannot read {}: {e}", path.display()))?
    } else {
        let mut store = PytorchStore::from_file(path);
        for (from, to) in model::TORCHVISION_NAMES {
            store = store.with_key_remapping(from, to);
        }
        let mut store = store.with_full_paths(keep.clone()).allow_partial(true);
        model.load_from(&mut store).map_err(|e| format!("cannot read {}: {e}", path.display()))?
    };
    if !result.errors.is_empty() {
        let e: Vec<String> = result.errors.iter().map(|e| e.to_string()).collect();
        return Err(format!("{}: {}", path.display(), e.join("; ")));
    }
    let missing: Vec<&String> = keep.iter().filter(|k| !result.applied.contains(k)).collect();
    if !missing.is_empty() {
        return Err(format!(
            "{} lacks the tensors {missing:?} (expected names conv1.weight ... fc8.bias, or torchvision's \
             features.0.weight ... classifier.6.bias; list a layer in classifier.pretrained_skip to keep it random)",
            path.display()
        ));
    }
    Ok(())
}

/// Register this crate's classifier.
pub fn register(registry: &mut Registry) {
    registry
        .classifiers
        .register(NAME, factory(|s, p: AlexNetParams| Ok(Box::new(AlexNet::new(s, p)?) as Box<dyn Classifier>)));
}

#[cfg(test)]
mod tests;
