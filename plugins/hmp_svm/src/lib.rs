//! `kind = "hmp_svm"`: the paper's "HMP Scene Folds" classifier. Hierarchical Matching
//! Pursuit features (two layers of K-SVD dictionaries with Batch-OMP codes, on grayscale and
//! RGB patches; see [`hmp`]) and one linear SVM per class (objects and background), each
//! against the rest (see [`svm`]). The SVMs are fitted by linfa-svm for small training sets and
//! by dual coordinate descent (liblinear's solver) for large ones; [`HmpSvm::last_fit`] says
//! which ran.

pub mod hmp;
pub mod ksvd;
pub mod omp;
pub mod rng;
pub mod svm;

use countertop_core::tensors::{TensorFile, TensorWriter};
use countertop_core::{ClassSet, Rgb8Image};
use countertop_traits::{Classifier, ConfigError, Context, Patch, PluginError, Registry, check, factory};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

pub use hmp::{Channel, Hmp, HmpConfig};
pub use svm::{LinearModel, Loss, Solver};

/// Parameters of `kind = "hmp_svm"`. Defaults are the HMP paper's released settings
/// (PAPER.md section 4) and `C = 10`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HmpSvmParams {
    /// Patches are resized to `patch_size x patch_size` pixels (>= the smallest size the
    /// layers and the pyramid fit in: 28 with the defaults).
    #[serde(default = "d_patch_size")]
    pub patch_size: u32,
    /// Code grayscale patches.
    #[serde(default = "d_true")]
    pub gray: bool,
    /// Code RGB patches (at least one of `gray` / `rgb`).
    #[serde(default = "d_true")]
    pub rgb: bool,
    /// Layer-1 patch side in pixels.
    #[serde(default = "d_l1_patch")]
    pub layer1_patch: u32,
    /// Layer-1 dictionary size (atoms).
    #[serde(default = "d_l1_atoms")]
    pub layer1_atoms: u32,
    /// Layer-1 non-zeros per code (<= atoms).
    #[serde(default = "d_l1_sparsity")]
    pub layer1_sparsity: u32,
    /// Layer-1 max-pooling cell side in code positions.
    #[serde(default = "d_l1_pool")]
    pub layer1_pool: u32,
    /// Layer-2 neighbourhood side in pooled cells.
    #[serde(default = "d_l2_patch")]
    pub layer2_patch: u32,
    /// Layer-2 dictionary size (atoms).
    #[serde(default = "d_l2_atoms")]
    pub layer2_atoms: u32,
    /// Layer-2 non-zeros per code (<= atoms).
    #[serde(default = "d_l2_sparsity")]
    pub layer2_sparsity: u32,
    /// Layer-2 inputs are divided by `max(norm, layer2_norm_floor)` (> 0).
    #[serde(default = "d_floor")]
    pub layer2_norm_floor: f64,
    /// Spatial pyramid levels, cells per side (non-empty, each >= 1).
    #[serde(default = "d_pyramid")]
    pub pyramid: Vec<u32>,
    /// K-SVD iterations per dictionary (>= 1).
    #[serde(default = "d_ksvd_iterations")]
    pub ksvd_iterations: u32,
    /// Training signals sampled per dictionary (>= the dictionary's atoms).
    #[serde(default = "d_ksvd_samples")]
    pub ksvd_samples: u32,
    /// At most this many training patches are used to learn the dictionaries (>= 1).
    #[serde(default = "d_dictionary_images")]
    pub dictionary_images: u32,
    /// SVM solver: "auto" (linfa below `auto_threshold` patches, else "dcd"), "linfa", "dcd".
    #[serde(default = "d_solver")]
    pub solver: Solver,
    /// Training-set size from which "auto" uses DCD.
    #[serde(default = "d_auto_threshold")]
    pub auto_threshold: u64,
    /// SVM loss for DCD: "hinge" (as linfa) or "squared_hinge". linfa always uses hinge.
    #[serde(default = "d_loss")]
    pub loss: Loss,
    /// SVM cost C (> 0).
    #[serde(default = "d_c")]
    pub c: f64,
    /// Solver stopping tolerance (> 0): DCD's projected-gradient gap, linfa's SMO eps.
    #[serde(default = "d_tolerance")]
    pub tolerance: f64,
    /// DCD: at most this many passes over the data (>= 1).
    #[serde(default = "d_max_iterations")]
    pub max_iterations: u64,
    /// Mixed with the context's seed for every random choice (dictionary samples and
    /// initialisation, DCD's visiting order).
    #[serde(default)]
    pub seed: u64,
}

fn d_patch_size() -> u32 {
    64
}
fn d_true() -> bool {
    true
}
fn d_l1_patch() -> u32 {
    5
}
fn d_l1_atoms() -> u32 {
    75
}
fn d_l1_sparsity() -> u32 {
    4
}
fn d_l1_pool() -> u32 {
    4
}
fn d_l2_patch() -> u32 {
    4
}
fn d_l2_atoms() -> u32 {
    150
}
fn d_l2_sparsity() -> u32 {
    10
}
fn d_floor() -> f64 {
    0.1
}
fn d_pyramid() -> Vec<u32> {
    vec![1, 2, 3]
}
fn d_ksvd_iterations() -> u32 {
    10
}
fn d_ksvd_samples() -> u32 {
    10_000
}
fn d_dictionary_images() -> u32 {
    300
}
fn d_solver() -> Solver {
    Solver::Auto
}
/// linfa-svm's dense-kernel SMO took 55 s for 1000 patches and 240 s for 2000 (4 classes,
/// 6300-dim HMP features, 2 threads), DCD 1.4 s and 2.3 s (`examples/bench_hmp.rs`): linfa
/// only for small sets.
fn d_auto_threshold() -> u64 {
    500
}
fn d_loss() -> Loss {
    Loss::Hinge
}
fn d_c() -> f64 {
    10.0
}
fn d_tolerance() -> f64 {
    1e-3
}
fn d_max_iterations() -> u64 {
    1000
}

impl Default for HmpSvmParams {
    fn default() -> Self {
        Self {
            patch_size: d_patch_size(),
            gray: true,
            rgb: true,
            layer1_patch: d_l1_patch(),
            layer1_atoms: d_l1_atoms(),
            layer1_sparsity: d_l1_sparsity(),
            layer1_pool: d_l1_pool(),
            layer2_patch: d_l2_patch(),
            layer2_atoms: d_l2_atoms(),
            layer2_sparsity: d_l2_sparsity(),
            layer2_norm_floor: d_floor(),
            pyramid: d_pyramid(),
            ksvd_iterations: d_ksvd_iterations(),
            ksvd_samples: d_ksvd_samples(),
            dictionary_images: d_dictionary_images(),
            solver: d_solver(),
            auto_threshold: d_auto_threshold(),
            loss: d_loss(),
            c: d_c(),
            tolerance: d_tolerance(),
            max_iterations: d_max_iterations(),
            seed: 0,
        }
    }
}

/// Which solver a fit used, and how it went.
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    /// "linfa" or "dcd".
    pub solver: &'static str,
    /// Training patches.
    pub patches: usize,
    /// Feature length.
    pub feature_dim: usize,
    /// DCD passes per class (empty for linfa).
    pub dcd_iterations: Vec<usize>,
    /// Whether every DCD fit reached the tolerance (true for linfa).
    pub converged: bool,
    /// Seconds spent learning dictionaries, extracting features, fitting SVMs.
    pub seconds_dictionaries: f64,
    /// See `seconds_dictionaries`.
    pub seconds_features: f64,
    /// See `seconds_dictionaries`.
    pub seconds_svm: f64,
}

#[derive(Debug, Clone)]
struct Fitted {
    hmp: Hmp,
    models: Vec<LinearModel>,
    report: FitReport,
}

/// The HMP + linear SVM classifier.
#[derive(Debug, Clone)]
pub struct HmpSvm {
    params: HmpSvmParams,
    config: HmpConfig,
    fitted: Option<Fitted>,
}

const NAME: &str = "hmp_svm";

impl HmpSvm {
    /// Check parameters and build.
    pub fn new(section: &str, params: HmpSvmParams) -> Result<Self, ConfigError> {
        let f = |k: &str| format!("{section}.{k}");
        let invalid = |k: &str, v: String, e: &str| ConfigError::Invalid { field: f(k), value: v, expected: e.into() };
        check::count(&f("layer1_patch"), params.layer1_patch.into(), 1, 64)?;
        check::count(&f("layer1_atoms"), params.layer1_atoms.into(), 1, 65_536)?;
        check::count(&f("layer1_sparsity"), params.layer1_sparsity.into(), 1, 1024)?;
        if params.layer1_sparsity > params.layer1_atoms {
            return Err(invalid("layer1_sparsity", params.layer1_sparsity.to_string(), "at most layer1_atoms"));
        }
        check::count(&f("layer1_pool"), params.layer1_pool.into(), 1, 256)?;
        check::count(&f("layer2_patch"), params.layer2_patch.into(), 1, 64)?;
        check::count(&f("layer2_atoms"), params.layer2_atoms.into(), 1, 65_536)?;
        check::count(&f("layer2_sparsity"), params.layer2_sparsity.into(), 1, 1024)?;
        if params.layer2_sparsity > params.layer2_atoms {
            return Err(invalid("layer2_sparsity", params.layer2_sparsity.to_string(), "at most layer2_atoms"));
        }
        check::positive(&f("layer2_norm_floor"), params.layer2_norm_floor)?;
        check::non_empty(&f("pyramid"), &params.pyramid)?;
        for (i, &l) in params.pyramid.iter().enumerate() {
            check::count(&f(&format!("pyramid.{i}")), l.into(), 1, 64)?;
        }
        if !params.gray && !params.rgb {
            return Err(invalid("rgb", "false".into(), "true when gray is false (at least one channel)"));
        }
        check::count(&f("ksvd_iterations"), params.ksvd_iterations.into(), 1, 10_000)?;
        let max_atoms = params.layer1_atoms.max(params.layer2_atoms);
        check::count(&f("ksvd_samples"), params.ksvd_samples.into(), max_atoms.into(), 100_000_000)?;
        check::count(&f("dictionary_images"), params.dictionary_images.into(), 1, 100_000)?;
        check::positive(&f("c"), params.c)?;
        check::positive(&f("tolerance"), params.tolerance)?;
        check::count(&f("max_iterations"), params.max_iterations, 1, 1_000_000_000)?;
        let config = HmpConfig {
            patch_size: params.patch_size as usize,
            channels: [(params.gray, Channel::Gray), (params.rgb, Channel::Rgb)]
                .into_iter()
                .filter_map(|(on, c)| on.then_some(c))
                .collect(),
            l1_patch: params.layer1_patch as usize,
            l1_atoms: params.layer1_atoms as usize,
            l1_sparsity: params.layer1_sparsity as usize,
            l1_pool: params.layer1_pool as usize,
            l2_patch: params.layer2_patch as usize,
            l2_atoms: params.layer2_atoms as usize,
            l2_sparsity: params.layer2_sparsity as usize,
            l2_norm_floor: params.layer2_norm_floor,
            pyramid: params.pyramid.iter().map(|&l| l as usize).collect(),
            ksvd_iterations: params.ksvd_iterations as usize,
            ksvd_samples: params.ksvd_samples as usize,
            dictionary_images: params.dictionary_images as usize,
        };
        // The smallest patch in which layer 2 has a code map as wide as the finest pyramid level.
        let finest = config.pyramid.iter().copied().max().unwrap_or(1);
        let min_size = (finest + config.l2_patch - 1) * config.l1_pool + config.l1_patch - 1;
        if (params.patch_size as usize) < min_size || params.patch_size > 1024 {
            return Err(invalid(
                "patch_size",
                params.patch_size.to_string(),
                &format!("an integer in [{min_size}, 1024] (layer 2's map must be at least {finest} cells wide)"),
            ));
        }
        Ok(Self { params, config, fitted: None })
    }

    /// The checked parameters.
    pub fn params(&self) -> &HmpSvmParams {
        &self.params
    }

    /// Length of the feature vector.
    pub fn feature_dim(&self) -> usize {
        self.config.feature_dim()
    }

    /// What the last `fit` did (solver, timings), `None` before `fit`.
    pub fn last_fit(&self) -> Option<&FitReport> {
        self.fitted.as_ref().map(|f| &f.report)
    }

    /// The learnt feature extractor, `None` before `fit`.
    pub fn hmp(&self) -> Option<&Hmp> {
        self.fitted.as_ref().map(|f| &f.hmp)
    }

    /// Whether a training set of `n` patches is fitted by linfa-svm (else DCD).
    pub fn uses_linfa(&self, n: usize) -> bool {
        match self.params.solver {
            Solver::Linfa => true,
            Solver::Dcd => false,
            Solver::Auto => (n as u64) < self.params.auto_threshold,
        }
    }

    fn prepare_all(&self, images: &[&Rgb8Image]) -> Result<Vec<hmp::Planes>, PluginError> {
        use rayon::prelude::*;
        images
            .par_iter()
            .enumerate()
            .map(|(i, im)| {
                hmp::prepare(im, self.config.patch_size)
                    .map_err(|e| PluginError::bad_input(NAME, format!("patch {i}: {e}")))
            })
            .collect()
    }
}

impl Classifier for HmpSvm {
    fn name(&self) -> &str {
        NAME
    }

    fn fit(&mut self, classes: &ClassSet, patches: &[Patch], ctx: &Context) -> Result<(), PluginError> {
        let k = classes.classes.len() + 1;
        if patches.is_empty() {
            return Err(PluginError::bad_input(NAME, "no training patches"));
        }
        if let Some((i, p)) = patches.iter().enumerate().find(|(_, p)| p.label >= k) {
            return Err(PluginError::bad_input(
                NAME,
                format!(
                    "patch {i} has label {} but there are {} classes plus background (labels 0..={})",
                    p.label,
                    k - 1,
                    k - 1
                ),
            ));
        }
        if let Some((i, p)) = patches.iter().enumerate().find(|(_, p)| p.image.width == 0 || p.image.height == 0) {
            return Err(PluginError::bad_input(
                NAME,
                format!("patch {i}: an empty {}x{} patch", p.image.width, p.image.height),
            ));
        }
        let seed = rng::mix(ctx.seed, self.params.seed);
        let t0 = Instant::now();
        // Dictionaries from a seeded subset of the patches; only those are kept as planes.
        let mut order: Vec<usize> = (0..patches.len()).collect();
        rng::Rng::seeded(rng::mix(seed, 3)).shuffle(&mut order);
        order.truncate(self.config.dictionary_images);
        order.sort_unstable();
        let planes = self.prepare_all(&order.iter().map(|&i| &patches[i].image).collect::<Vec<_>>())?;
        let hmp = Hmp::learn(self.config.clone(), &planes, rng::mix(seed, 1))
            .map_err(|e| PluginError::bad_input(NAME, format!("dictionary learning: {e}")))?;
        drop(planes);
        let t1 = Instant::now();
        let x = hmp
            .features_of_images(&patches.iter().map(|p| &p.image).collect::<Vec<_>>())
            .map_err(|(i, e)| PluginError::bad_input(NAME, format!("patch {i}: {e}")))?;
        let t2 = Instant::now();
        let labels: Vec<usize> = patches.iter().map(|p| p.label).collect();
        let use_linfa = self.uses_linfa(patches.len());
        let opts = svm::DcdOptions {
            c: self.params.c,
            loss: self.params.loss,
            tolerance: self.params.tolerance,
            max_iterations: self.params.max_iterations as usize,
            seed: rng::mix(seed, 2),
        };
        let dim = self.config.feature_dim();
        let (models, outcomes) =
            svm::one_vs_rest(&x, dim, &labels, k, use_linfa, &opts).map_err(|e| PluginError::bad_input(NAME, e))?;
        let t3 = Instant::now();
        let report = FitReport {
            solver: if use_linfa { "linfa" } else { "dcd" },
            patches: patches.len(),
            feature_dim: dim,
            dcd_iterations: outcomes.iter().flatten().map(|o| o.iterations).collect(),
            converged: outcomes.iter().flatten().all(|o| o.converged),
            seconds_dictionaries: (t1 - t0).as_secs_f64(),
            seconds_features: (t2 - t1).as_secs_f64(),
            seconds_svm: (t3 - t2).as_secs_f64(),
        };
        self.fitted = Some(Fitted { hmp, models, report });
        Ok(())
    }

    fn can_save(&self) -> bool {
        true
    }

    /// `hmp_svm.safetensors`: per channel (`gray`, `rgb`) the layer-1 and layer-2 dictionaries
    /// (`{channel}.l{1,2}.atoms`, `[atoms, dim]`, and their Gram matrices), and the SVMs'
    /// weights `svm.w` (`[classes + 1, feature_dim]`) and biases `svm.b`, all `float64`; the
    /// metadata holds the architecture they were learnt for.
    fn save(&self, dir: &Path) -> Result<(), PluginError> {
        let f = self
            .fitted
            .as_ref()
            .ok_or_else(|| PluginError::bad_input(NAME, "save called before fit: train the classifier first"))?;
        let mut w = TensorWriter::new();
        for d in &f.hmp.dicts {
            let c = channel_name(d.channel);
            for (layer, dict) in [("l1", &d.l1), ("l2", &d.l2)] {
                w.f64(&format!("{c}.{layer}.atoms"), &[dict.atoms, dict.dim], &dict.data);
                w.f64(&format!("{c}.{layer}.gram"), &[dict.atoms, dict.atoms], &dict.gram);
            }
        }
        let dim = self.config.feature_dim();
        let weights: Vec<f64> = f.models.iter().flat_map(|m| m.w.iter().copied()).collect();
        w.f64("svm.w", &[f.models.len(), dim], &weights);
        w.f64("svm.b", &[f.models.len()], &f.models.iter().map(|m| m.b).collect::<Vec<_>>());
        w.meta("config", format!("{:?}", self.config));
        w.meta("solver", f.report.solver);
        w.write(&dir.join("hmp_svm.safetensors"))
            .map_err(|e| PluginError::External { plugin: NAME.into(), message: e.to_string() })
    }

    fn load(&mut self, classes: &ClassSet, dir: &Path) -> Result<(), PluginError> {
        let path = dir.join("hmp_svm.safetensors");
        let ext = |m: String| PluginError::External { plugin: NAME.into(), message: m };
        let file = TensorFile::read(&path).map_err(|e| ext(e.to_string()))?;
        let config = file.meta("config").map_err(|e| ext(e.to_string()))?;
        if config != format!("{:?}", self.config) {
            return Err(ext(format!("{}: learnt for another architecture ({config})", path.display())));
        }
        let mut dicts = Vec::new();
        for &channel in &self.config.channels {
            let c = channel_name(channel);
            let dict = |layer: &str| -> Result<omp::Dictionary, PluginError> {
                let (shape, data) = file.f64(&format!("{c}.{layer}.atoms")).map_err(|e| ext(e.to_string()))?;
                let (_, gram) = file.f64(&format!("{c}.{layer}.gram")).map_err(|e| ext(e.to_string()))?;
                let [atoms, dim] = shape[..] else {
                    return Err(ext(format!("{}: {c}.{layer}.atoms is not 2-D", path.display())));
                };
                if gram.len() != atoms * atoms || data.len() != atoms * dim {
                    return Err(ext(format!("{}: {c}.{layer} has inconsistent sizes", path.display())));
                }
                Ok(omp::Dictionary { dim, atoms, data, gram })
            };
            dicts.push(hmp::ChannelDicts { channel, l1: dict("l1")?, l2: dict("l2")? });
        }
        let (shape, weights) = file.f64("svm.w").map_err(|e| ext(e.to_string()))?;
        let (_, biases) = file.f64("svm.b").map_err(|e| ext(e.to_string()))?;
        let dim = self.config.feature_dim();
        let k = classes.classes.len() + 1;
        if shape != [k, dim] || biases.len() != k {
            return Err(ext(format!(
                "{}: SVMs of shape {shape:?}, expected [{k}, {dim}] ({} classes and background)",
                path.display(),
                k - 1
            )));
        }
        let models = weights.chunks_exact(dim).zip(&biases).map(|(w, &b)| LinearModel { w: w.to_vec(), b }).collect();
        let report = FitReport {
            solver: "loaded",
            patches: 0,
            feature_dim: dim,
            dcd_iterations: Vec::new(),
            converged: true,
            seconds_dictionaries: 0.0,
            seconds_features: 0.0,
            seconds_svm: 0.0,
        };
        self.fitted =
            Some(Fitted { hmp: Hmp { config: self.config.clone(), dicts, ksvd_errors: Vec::new() }, models, report });
        Ok(())
    }

    fn score(&self, patches: &[Rgb8Image]) -> Result<Vec<Vec<f32>>, PluginError> {
        let f = self
            .fitted
            .as_ref()
            .ok_or_else(|| PluginError::bad_input(NAME, "score called before fit: train the classifier first"))?;
        let x = f
            .hmp
            .features_of_images(&patches.iter().collect::<Vec<_>>())
            .map_err(|(i, e)| PluginError::bad_input(NAME, format!("patch {i}: {e}")))?;
        let dim = self.config.feature_dim();
        Ok((0..patches.len())
            .map(|i| f.models.iter().map(|m| m.decision(&x[i * dim..(i + 1) * dim]) as f32).collect())
            .collect())
    }
}

fn channel_name(c: Channel) -> &'static str {
    match c {
        Channel::Gray => "gray",
        Channel::Rgb => "rgb",
    }
}

/// Register this crate's classifier (`kind = "hmp_svm"`).
pub fn register(registry: &mut Registry) {
    registry
        .classifiers
        .register(NAME, factory(|s, p: HmpSvmParams| Ok(Box::new(HmpSvm::new(s, p)?) as Box<dyn Classifier>)));
}
