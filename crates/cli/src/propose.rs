//! `countertop propose`: the single-view 3D proposals of one RGB-D pair of a user's own, with
//! an experiment file's settings or the defaults; boxes, cuboids and planes in proposals.json,
//! the best boxes drawn in proposals.png, and everything in a recording (propose.rrd).

use crate::parse_list;
use anyhow::{Context as _, Result, bail};
use countertop_core::{Frame, FrameSource, Intrinsics, Pose, Scene};
use countertop_traits::Registry;
use std::path::{Path, PathBuf};

/// What `propose` is given: its command-line arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct ProposeArgs {
    /// Colour image (PNG, JPEG or TIFF), or an organized PCD cloud (colour and depth in
    /// one file; then --depth and --intrinsics may be left out).
    #[arg(long)]
    pub color: PathBuf,
    /// 16-bit depth PNG or TIFF registered to the colour image (default: --color when it
    /// is a .pcd cloud).
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Depth units per metre (1000 for millimetres, 5000 for TUM).
    #[arg(long, default_value_t = 1000.0)]
    pub depth_units_per_m: f32,
    /// Colour intrinsics `fx,fy,cx,cy` in pixels (OpenCV convention); for a .pcd cloud,
    /// recovered from its grid when left out.
    #[arg(long, value_name = "FX,FY,CX,CY")]
    pub intrinsics: Option<String>,
    /// An experiment file whose `[planes]`, `[clusterer]` and `[proposals]` are used (its
    /// single-view method, or its multi-view one's parameters on this one frame).
    #[arg(long, value_name = "EXPERIMENT")]
    pub config: Option<PathBuf>,
    /// The settings used without --config: `real` (real depth cameras: the planes,
    /// clusterer and single-view settings of experiments/real/pcl.toml) or `paper` (the
    /// plugins' defaults, the paper's pipeline as set for the built-in kitchens).
    #[arg(long, value_enum, default_value_t = Profile::Real, conflicts_with = "config")]
    pub profile: Profile,
    /// Mean-shift radii in metres, comma separated (default: the experiment's, else the
    /// profile's: 0.03,0.05,0.08,0.12,0.16,0.24 for `real`, 0.02,0.04 for `paper`).
    #[arg(long)]
    pub radii_m: Option<String>,
    /// At most this many proposals (1 to 1000000; default: the experiment's, else the
    /// profile's: 1000 for `real`, 3000 for `paper`).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub max_proposals: Option<u64>,
    /// Boxes drawn in proposals.png and shown in the recording (best first).
    #[arg(long, default_value_t = 30)]
    pub draw: usize,
    /// Output directory (created).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// The scene name inside the recording (`world/propose/...`).
const SCENE: &str = "propose";
/// The method name: single view, whatever the file's method was called.
const METHOD: &str = "single_view";

/// The settings `propose` uses when no experiment file is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Profile {
    /// Real depth cameras (Kinect, Xtion, RealSense): the planes, clusterer and single-view
    /// settings of experiments/real/pcl.toml, chosen on PCL's Kinect frames and checked on
    /// frames held out from that choice (tests/real/pcl_heldout, tests/real/tum_heldout).
    #[default]
    Real,
    /// The plugins' own defaults: the paper's pipeline as set for the built-in kitchens'
    /// noise-free rendered depth.
    Paper,
}

/// The experiment file whose settings are the `real` profile, built in.
const REAL_PROFILE_FILE: &str = "experiments/real/pcl.toml";
const REAL_PROFILE: &str = include_str!("../../../experiments/real/pcl.toml");

fn table(s: &str) -> Result<toml::Value> {
    Ok(toml::Value::Table(toml::from_str(s)?))
}

/// Set parameter `key` of a `kind = ...` section: in its kind's subtable when it has one, else
/// directly in the section (both are how experiment files write parameters).
fn set_param(section: &mut toml::Value, key: &str, value: toml::Value) {
    let Some(t) = section.as_table_mut() else { return };
    let kind = t.get("kind").and_then(|k| k.as_str()).map(str::to_string);
    match kind.and_then(|k| t.get_mut(&k)).and_then(|v| v.as_table_mut()) {
        Some(sub) => {
            sub.insert(key.into(), value);
        }
        None => {
            t.insert(key.into(), value);
        }
    }
}

/// The experiment's 3D method for one frame: its `single_view` method, else its `multi_view`
/// one (the same parameters), as a section of kind `single_view`.
fn one_frame_method(proposals: &toml::Value, file: &Path) -> Result<toml::Value> {
    let methods: Vec<&toml::Value> = match proposals {
        toml::Value::Array(a) => a.iter().collect(),
        v => vec![v],
    };
    let kind_of = |m: &toml::Value| m.get("kind").and_then(|k| k.as_str()).unwrap_or("").to_string();
    let chosen = methods
        .iter()
        .find(|m| kind_of(m) == "single_view")
        .or_else(|| methods.iter().find(|m| kind_of(m) == "multi_view"))
        .ok_or_else(|| {
            anyhow::anyhow!(
                "{}: [proposals] has no 3D method (kind \"single_view\" or \"multi_view\"); its kinds: {}",
                file.display(),
                methods.iter().map(|m| format!("\"{}\"", kind_of(m))).collect::<Vec<_>>().join(", ")
            )
        })?;
    let mut t = chosen.as_table().cloned().unwrap_or_default();
    let kind = kind_of(chosen);
    t.remove("name");
    t.insert("kind".into(), toml::Value::String(METHOD.into()));
    if kind == "multi_view"
        && let Some(sub) = t.remove("multi_view")
    {
        t.insert(METHOD.into(), sub);
    }
    Ok(toml::Value::Table(t))
}

/// Run `countertop propose`.
pub fn propose(registry: &Registry, a: &ProposeArgs) -> Result<()> {
    // Depth units per metre: 1 (metres) to 1e6 (micrometres); 1000 for millimetres.
    if !(a.depth_units_per_m.is_finite() && (1.0..=1e6).contains(&a.depth_units_per_m)) {
        bail!(
            "--depth-units-per-m {}: expected a number from 1 (metres) to 1000000 (1000 for millimetres, 5000 for TUM)",
            a.depth_units_per_m
        );
    }
    let is_pcd = countertop_core::images::is_pcd(&a.color);
    let depth_path = match (&a.depth, is_pcd) {
        (Some(d), _) => d.clone(),
        (None, true) => a.color.clone(),
        (None, false) => bail!("--depth: required unless --color is an organized .pcd cloud ({})", a.color.display()),
    };
    let k = match (&a.intrinsics, is_pcd) {
        (Some(k), _) => Some(parse_list(k, "--intrinsics", Some(4))?),
        (None, true) => None,
        (None, false) => bail!(
            "--intrinsics FX,FY,CX,CY: required unless --color is an organized .pcd cloud (its camera is recovered \
             from its grid)"
        ),
    };
    let radii = a.radii_m.as_deref().map(|r| parse_list(r, "--radii-m", None)).transpose()?;
    // The settings: the experiment file's sections, or the defaults.
    let (planes_t, clusterer_t, mut proposals_t, settings) = match &a.config {
        Some(p) => {
            let (file, _) = countertop_runner::config::load_experiment(p, &[])?;
            let method = one_frame_method(&file.proposals, p)?;
            (file.planes, file.clusterer, method, p.display().to_string())
        }
        None if a.profile == Profile::Real => {
            let file: toml::Table =
                toml::from_str(REAL_PROFILE).with_context(|| format!("the built-in copy of {REAL_PROFILE_FILE}"))?;
            let section = |k: &str| {
                file.get(k).cloned().ok_or_else(|| anyhow::anyhow!("the built-in {REAL_PROFILE_FILE} has no [{k}]"))
            };
            let method = one_frame_method(&section("proposals")?, Path::new(REAL_PROFILE_FILE))?;
            (
                section("planes")?,
                section("clusterer")?,
                method,
                format!("the real-depth profile: {REAL_PROFILE_FILE}'s settings; --profile paper for the paper's"),
            )
        }
        None => (
            table("kind = \"hough\"")?,
            table("kind = \"mean_shift\"")?,
            table("kind = \"single_view\"")?,
            "the paper profile: the plugins' defaults".to_string(),
        ),
    };
    if let Some(r) = &radii {
        set_param(&mut proposals_t, "radii_m", toml::Value::Array(r.iter().map(|x| toml::Value::Float(*x)).collect()));
    }
    if let Some(n) = a.max_proposals {
        set_param(&mut proposals_t, "max_per_frame", toml::Value::Integer(n as i64));
    }
    let where_ = |what: &str| match &a.config {
        Some(p) => format!("{}: [{what}]", p.display()),
        None => format!("[{what}]"),
    };
    let planes = registry.plane_detectors.build("planes", &planes_t).with_context(|| where_("planes"))?;
    let clusterer = registry.clusterers.build("clusterer", &clusterer_t).with_context(|| where_("clusterer"))?;
    let generator =
        registry.proposal_generators.build("proposals", &proposals_t).with_context(|| where_("proposals"))?;
    // The single-view generator itself (the registry's is a trait object), for the frame's
    // cuboids, planes and cloud beside its boxes.
    let params: countertop_plugin_proposals3d::Proposals3dParams = generator
        .resolved
        .get(METHOD)
        .cloned()
        .ok_or_else(|| anyhow::anyhow!("{}: no resolved `{METHOD}` parameters", where_("proposals")))?
        .try_into()
        .with_context(|| where_("proposals"))?;
    let single_view =
        countertop_plugin_proposals3d::SingleView::new("proposals", params).with_context(|| where_("proposals"))?;

    let intrinsics = match k {
        Some(k) => {
            let (w, h) = countertop_core::Rgb8Image::read(&a.color).map(|c| (c.width, c.height))?;
            let intrinsics = Intrinsics::pinhole(w, h, k[0], k[1], k[2], k[3]);
            intrinsics.validate().map_err(|e| anyhow::anyhow!("--intrinsics: {e}"))?;
            intrinsics
        }
        None => {
            let k = countertop_core::pcd::read(&a.color)?.recover_intrinsics()?;
            eprintln!(
                "intrinsics recovered from {}'s grid: fx {:.2} fy {:.2} cx {:.2} cy {:.2}",
                a.color.display(),
                k.fx,
                k.fy,
                k.cx,
                k.cy
            );
            k
        }
    };
    let depth_units_per_m = if countertop_core::images::is_pcd(&depth_path) { 1.0 } else { a.depth_units_per_m };
    let frame = Frame {
        name: a.color.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "frame".into()),
        intrinsics: intrinsics.clone(),
        world_from_camera: Some(Pose::identity()),
        source: FrameSource::Files {
            color_path: a.color.clone(),
            depth_path: depth_path.clone(),
            depth_units_per_m,
            depth_encoding: Default::default(),
        },
    };
    let images = frame.load().with_context(|| format!("reading {} and {}", a.color.display(), depth_path.display()))?;
    let scene = Scene {
        name: SCENE.into(),
        frames: vec![frame],
        classes: countertop_core::ClassSet::default(),
        ground_truth: None,
        sparse: None,
        source_dir: None,
        poses_metric: true,
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;

    // The recording: the frame, its cloud, and what the plugins log (planes, levels, clusters).
    use countertop_record::{Recorder, Scope, ScopedSink, colors, paths};
    let rrd = a.out.join("propose.rrd");
    let rec = Recorder::to_file(
        &rrd,
        &format!("countertop-propose-{}", scene.frames[0].name),
        400_000,
        Some(countertop_record::blueprint(&[SCENE.to_string()], &[])),
    )?;
    rec.set_name(&format!("propose {}", a.color.display()))?;
    rec.scene_root(SCENE)?;
    let sink = ScopedSink::new(&rec, Scope::method(SCENE, METHOD));
    let ctx = countertop_traits::Context::new(0).with_sink(&sink);
    let input = countertop_traits::ProposalInput {
        scene: &scene,
        fused_in_world: None,
        plane_detector: planes.plugin.as_ref(),
        clusterer: clusterer.plugin.as_ref(),
    };
    let frame = &scene.frames[0];
    let result = single_view
        .propose_frame_3d(frame, &input, &ctx)
        .with_context(|| format!("scene {SCENE}: proposal generator `{METHOD}`"))?;
    let (cloud, set) = (
        result.cloud,
        countertop_traits::ProposalSet {
            proposals3d: result.proposals3d,
            per_frame: vec![result.boxes],
            planes: result.planes,
        },
    );
    let props = set.per_frame.first().cloned().unwrap_or_default();
    rec.cloud(&paths::fused(SCENE), &cloud, 0.004)?;
    let cuboids: Vec<countertop_core::Cuboid> = set.proposals3d.iter().map(|p| p.cuboid).collect();
    rec.cuboids(&paths::proposals3d(SCENE, METHOD), &cuboids, &[], colors::PROPOSAL)?;
    rec.set_frame(0);
    rec.camera(&paths::camera(SCENE), &intrinsics, &Pose::identity())?;
    rec.rgb(&paths::rgb(SCENE), &images.color)?;
    rec.depth(&paths::depth(SCENE), &images.depth)?;
    let shown: Vec<countertop_core::Box2> = props.iter().take(a.draw).map(|p| p.bbox).collect();
    let labels: Vec<String> = (1..=shown.len()).map(|r| format!("#{r}")).collect();
    rec.boxes2d(&paths::proposals2d(SCENE, METHOD), &shown, &labels, colors::PROPOSAL)?;
    rec.flush()?;
    drop(rec);

    let json = serde_json::json!({
        "color": a.color.display().to_string(),
        "depth": depth_path.display().to_string(),
        "settings": settings,
        "parameters": {
            "planes": planes.resolved,
            "clusterer": clusterer.resolved,
            "proposals": generator.resolved,
        },
        "pixel_convention": "(0, 0) is the top-left corner of the top-left pixel; boxes are [min, max)",
        "camera_frame": "cuboids and planes in the camera's frame, metres: x right, y down, z forward (OpenCV)",
        "score": "the rank of a box: the number of the frame's points in its cuboid, per cluster for a group of clusters (ranking = \"points\"), or that number discounted for nearly flat clusters (ranking = \"objectness\"); boxes are listed best first",
        "proposals": props.iter().map(|p| serde_json::json!({
            "bbox": p.bbox,
            "score": p.score,
            "cuboid": p.proposal3d,
        })).collect::<Vec<_>>(),
        "cuboids": set.proposals3d.iter().map(|p| serde_json::json!({
            "min_m": p.cuboid.min_m,
            "max_m": p.cuboid.max_m,
            "points": p.point_indices.len(),
            "planes_removed_fraction": p.origin.planes_removed_fraction,
            "radius_m": p.origin.radius_m,
            "clusters": p.origin.clusters,
        })).collect::<Vec<_>>(),
        "planes": set.planes.iter().map(|p| serde_json::json!({
            "normal": p.normal,
            "distance_m": p.distance_m,
            "inliers": p.inliers.len(),
        })).collect::<Vec<_>>(),
        "cloud_points": cloud.len(),
    });
    std::fs::write(a.out.join("proposals.json"), serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("writing {}", a.out.join("proposals.json").display()))?;
    let mut img = images.color.clone();
    for (n, p) in props.iter().take(a.draw).enumerate() {
        draw_box(&mut img, &p.bbox, countertop_record::palette(n));
    }
    img.write(&a.out.join("proposals.png"))?;
    println!(
        "{} proposals from {} cuboids and {} planes ({settings}) written to {} ({} drawn in proposals.png)",
        props.len(),
        set.proposals3d.len(),
        set.planes.len(),
        a.out.display(),
        a.draw.min(props.len())
    );
    println!("look at it with: rerun {}", rrd.display());
    Ok(())
}

/// Draw a 2-pixel rectangle outline (no crate needed for four lines).
fn draw_box(img: &mut countertop_core::Rgb8Image, b: &countertop_core::Box2, rgb: [u8; 3]) {
    let Some(b) = b.clip(img.width, img.height) else { return };
    let (x0, y0) = (b.min_x as u32, b.min_y as u32);
    let (x1, y1) = ((b.max_x as u32).saturating_sub(1), (b.max_y as u32).saturating_sub(1));
    for t in 0..2u32 {
        for x in x0..=x1 {
            img.put(x, (y0 + t).min(y1), rgb);
            img.put(x, y1.saturating_sub(t).max(y0), rgb);
        }
        for y in y0..=y1 {
            img.put((x0 + t).min(x1), y, rgb);
            img.put(x1.saturating_sub(t).max(x0), y, rgb);
        }
    }
}
