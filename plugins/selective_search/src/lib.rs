//! # Selective Search, the 2D baseline proposal generator
//!
//! Uijlings, van de Sande, Gevers and Smeulders, "Selective Search for Object Recognition",
//! IJCV 104(2), 2013, as OpenCV's `cv::ximgproc::segmentation::SelectiveSearchSegmentation`
//! implements it (`switchToSelectiveSearchFast()` and `switchToSingleStrategy()`):
//!
//! 1. the frame is converted to HSV and Lab (OpenCV's 8-bit encodings; [`color`]);
//! 2. each is over-segmented by Felzenszwalb-Huttenlocher ([`felzenszwalb`]) for every `k` of
//!    `ks` (OpenCV's fast mode: 150, 300, 450), with `sigma` 0.8 and `min_size` 100;
//! 3. each segmentation is grouped hierarchically ([`grouping`]) with two strategies:
//!    colour + fill + texture + size, and fill + texture + size;
//! 4. every region of every hierarchy gets the rank `level * u`, `u` uniform in `[0, 1)`
//!    (seeded), all regions are sorted by rank, smallest first, exact duplicate boxes
//!    dropped, and the first `budget_per_frame` kept.
//!
//! The fast mode thus runs 2 colour spaces x 3 `k` x 2 strategies = 12 hierarchies. (The
//! paper's fast mode uses `k` = 50 and 100; OpenCV's, which this follows by default, uses
//! 150, 300 and 450. Set `ks = [50, 100]` for the paper's.) `single` mode is OpenCV's
//! single strategy: HSV, `k` = 200, colour + fill + texture + size.
//!
//! No 3D proposals; boxes follow [`Box2`]'s convention (a region covering pixel columns
//! `x0..=x1` is `[x0, x1 + 1)`).

pub mod color;
pub mod felzenszwalb;
pub mod grouping;
pub mod opencv;
pub mod texture;

pub use felzenszwalb::{Connectivity, FhParams, Segmentation, segment};
pub use grouping::{Hierarchy, Regions, Strategy, group};

use countertop_core::{Box2, Proposal2d, Rgb8Image};
use countertop_traits::{
    Built, ConfigError, Context, PluginError, ProposalGenerator, ProposalInput, ProposalSet, ProposalUses, Registry,
    check, parse_params,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;

/// Which of OpenCV's configurations to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// `switchToSelectiveSearchFast`: HSV and Lab, every `k`, both strategies.
    Fast,
    /// `switchToSingleStrategy`: HSV, every `k`, colour + fill + texture + size.
    Single,
}

/// Parameters of `kind = "selective_search"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelectiveSearchParams {
    /// `"fast"` (default) or `"single"`.
    #[serde(default = "d_mode")]
    pub mode: Mode,
    /// Felzenszwalb-Huttenlocher `k` values (each > 0). Default: OpenCV's, `[150, 300, 450]`
    /// in fast mode and `[200]` in single mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ks: Option<Vec<f64>>,
    /// Gaussian pre-filter of the segmentation, pixels (> 0).
    #[serde(default = "d_sigma")]
    pub sigma: f64,
    /// Smallest initial segment, pixels (OpenCV's default 100).
    #[serde(default = "d_min_size")]
    pub min_size: u64,
    /// At most this many boxes per frame (>= 1), in rank order.
    #[serde(default = "d_budget")]
    pub budget_per_frame: u64,
    /// Downscale frames taller than this (pixels, >= 8) before searching, and scale the boxes
    /// back: a speed-up. Unset: full resolution, as OpenCV.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resize_to_height: Option<u64>,
    /// Segmentation graph: `"four"` (OpenCV, default) or `"eight"` (the paper's code).
    #[serde(default = "d_connectivity")]
    pub connectivity: Connectivity,
}

fn d_mode() -> Mode {
    Mode::Fast
}
fn d_sigma() -> f64 {
    0.8
}
fn d_min_size() -> u64 {
    100
}
fn d_budget() -> u64 {
    3000
}
fn d_connectivity() -> Connectivity {
    Connectivity::Four
}

impl Default for SelectiveSearchParams {
    fn default() -> Self {
        Self {
            mode: d_mode(),
            ks: None,
            sigma: d_sigma(),
            min_size: d_min_size(),
            budget_per_frame: d_budget(),
            resize_to_height: None,
            connectivity: d_connectivity(),
        }
    }
}

impl SelectiveSearchParams {
    /// The `k` values used: `ks`, or the mode's OpenCV default.
    pub fn effective_ks(&self) -> Vec<f64> {
        match (&self.ks, self.mode) {
            (Some(ks), _) => ks.clone(),
            (None, Mode::Fast) => vec![150.0, 300.0, 450.0],
            (None, Mode::Single) => vec![200.0],
        }
    }

    /// Check ranges; `section` is the dotted path for messages.
    pub fn validate(&self, section: &str) -> Result<(), ConfigError> {
        let ks = self.effective_ks();
        check::non_empty(&format!("{section}.ks"), &ks)?;
        for (i, k) in ks.iter().enumerate() {
            check::in_range(&format!("{section}.ks[{i}]"), *k, 1e-3, 1e6)?;
        }
        check::in_range(&format!("{section}.sigma"), self.sigma, 1e-3, 100.0)?;
        check::count(&format!("{section}.budget_per_frame"), self.budget_per_frame, 1, 1_000_000)?;
        if let Some(h) = self.resize_to_height {
            check::count(&format!("{section}.resize_to_height"), h, 8, 20_000)?;
        }
        if self.min_size > u64::from(u32::MAX) {
            return Err(ConfigError::Invalid {
                field: format!("{section}.min_size"),
                value: self.min_size.to_string(),
                expected: format!("an integer <= {}", u32::MAX),
            });
        }
        Ok(())
    }
}

/// A ranked box of one hierarchy.
struct Ranked {
    rank: f64,
    rect: grouping::PixelRect,
}

/// SplitMix64: a seed per (frame, hierarchy) from the run's seed.
fn mix(seed: u64, a: u64, b: u64) -> u64 {
    let mut z = seed ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Selective search on one image: boxes best first (smallest rank first), at most
/// `params.budget_per_frame`, in the image's pixel frame. `seed` drives the ranking.
/// An empty image gives no boxes.
pub fn selective_search(image: &Rgb8Image, params: &SelectiveSearchParams, seed: u64) -> Vec<Proposal2d> {
    if image.width == 0 || image.height == 0 || image.data.len() != image.width as usize * image.height as usize * 3 {
        return Vec::new();
    }
    let scaled;
    let (work, scale) = match params.resize_to_height {
        Some(h) if u64::from(image.height) > h => {
            let h = h as u32;
            let w = ((image.width as f64 * h as f64 / image.height as f64).round() as u32).max(1);
            scaled = image.resize_bilinear(w, h);
            (&scaled, (image.width as f32 / w as f32, image.height as f32 / h as f32))
        }
        _ => (image, (1.0, 1.0)),
    };
    let (w, h) = (work.width as usize, work.height as usize);
    let spaces: Vec<fn([u8; 3]) -> [u8; 3]> = match params.mode {
        Mode::Fast => vec![color::rgb_to_hsv, color::rgb_to_lab],
        Mode::Single => vec![color::rgb_to_hsv],
    };
    let strategies: &[Strategy] = match params.mode {
        Mode::Fast => &[Strategy::ColorTextureSizeFill, Strategy::TextureSizeFill],
        Mode::Single => &[Strategy::ColorTextureSizeFill],
    };
    let ks = params.effective_ks();
    let mut ranked: Vec<Ranked> = Vec::new();
    let mut hierarchy_index = 0u64;
    for space in spaces {
        let converted = color::convert(&work.data, space);
        // The texture maps depend on the image only, so they are shared by every k (OpenCV
        // recomputes them per segmentation, with the same result).
        let mut texture_bins = Vec::with_capacity(3 * texture::ORIENTATIONS);
        for c in 0..3 {
            let channel: Vec<u8> = converted.chunks_exact(3).map(|p| p[c]).collect();
            texture_bins.extend(texture::oriented_bins(&channel, w, h));
        }
        for &k in &ks {
            let fh = FhParams {
                k: k as f32,
                sigma: params.sigma as f32,
                min_size: params.min_size.min(u64::from(u32::MAX)) as u32,
                connectivity: params.connectivity,
            };
            let seg = segment(&converted, work.width, work.height, 3, &fh);
            let regions = Regions::new(&seg, &converted, &texture_bins);
            for &strategy in strategies {
                let hierarchy = group(&regions, strategy);
                let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, 1, hierarchy_index));
                hierarchy_index += 1;
                for (rect, level) in hierarchy.rects.iter().zip(&hierarchy.levels) {
                    let u: f64 = rng.random();
                    ranked.push(Ranked { rank: u * f64::from(*level), rect: *rect });
                }
            }
        }
    }
    ranked.sort_by(|a, b| a.rank.total_cmp(&b.rank));
    let mut seen = HashSet::new();
    let mut out = Vec::new();
    for r in ranked {
        if out.len() as u64 >= params.budget_per_frame {
            break;
        }
        if !seen.insert(r.rect) {
            continue;
        }
        let [x0, y0, x1, y1] = r.rect;
        let b = Box2::from_pixel_range(x0, y0, x1, y1);
        let b = Box2::new(b.min_x * scale.0, b.min_y * scale.1, b.max_x * scale.0, b.max_y * scale.1);
        let Some(bbox) = b.clip(image.width, image.height) else { continue };
        out.push(Proposal2d { bbox, score: (1.0 / (1.0 + r.rank)) as f32, proposal3d: None });
    }
    out
}

/// `kind = "selective_search"`.
#[derive(Debug, Clone)]
pub struct SelectiveSearch {
    params: SelectiveSearchParams,
}

impl SelectiveSearch {
    /// A generator with checked parameters.
    pub fn new(params: SelectiveSearchParams) -> Result<Self, ConfigError> {
        params.validate("proposals")?;
        Ok(Self { params })
    }

    /// Its parameters.
    pub fn params(&self) -> &SelectiveSearchParams {
        &self.params
    }
}

impl ProposalGenerator for SelectiveSearch {
    fn name(&self) -> &str {
        "selective_search"
    }

    fn uses(&self) -> ProposalUses {
        ProposalUses::FRAMES_ONLY
    }

    fn propose(&self, input: &ProposalInput<'_>, ctx: &Context) -> Result<ProposalSet, PluginError> {
        let per_frame = input
            .scene
            .frames
            .par_iter()
            .enumerate()
            .map(|(f, frame)| {
                let images = frame.load()?;
                Ok(selective_search(&images.color, &self.params, mix(ctx.seed, 2, f as u64)))
            })
            .collect::<Result<Vec<_>, PluginError>>()?;
        Ok(ProposalSet { proposals3d: Vec::new(), per_frame, planes: Vec::new() })
    }
}

/// Build from a TOML section: parse, fill in the mode's default `ks`, validate.
fn build(section: &str, value: &toml::Value) -> Result<Built<dyn ProposalGenerator>, ConfigError> {
    let mut params: SelectiveSearchParams = parse_params(section, value)?;
    params.ks = Some(params.effective_ks());
    params.validate(section)?;
    let resolved = toml::Table::try_from(&params).map_err(|e| ConfigError::Invalid {
        field: section.into(),
        value: "?".into(),
        expected: format!("parameters that serialise to TOML ({e})"),
    })?;
    Ok(Built {
        plugin: Box::new(SelectiveSearch { params }),
        resolved,
        params_type: Some(std::any::type_name::<SelectiveSearchParams>()),
    })
}

/// Register `selective_search` as a proposal generator.
pub fn register(registry: &mut Registry) {
    registry.proposal_generators.register("selective_search", Box::new(build));
}
