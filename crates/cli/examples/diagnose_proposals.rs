//! Which 3D proposals come closest to one object of a built-in `small` kitchen, and why the
//! others miss: `cargo run -p countertop-cli --example diagnose_proposals -- <scene> <instance>`.

use countertop_core::{Cuboid, PointCloud};
use countertop_pipeline::fusion::{FusionParams, fuse};
use countertop_pipeline::proposals::{ClusterProposalParams, cluster_proposals};
use countertop_traits::Context;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let si: usize = args.get(1).map_or(Ok(0), |s| s.parse())?;
    let inst: u32 = args.get(2).map_or(Ok(0), |s| s.parse())?;
    let exp: toml::Table = toml::from_str(&std::fs::read_to_string(
        std::env::var("EXP").unwrap_or_else(|_| "experiments/benchmark.toml".into()),
    )?)?;
    let synth = countertop_synth::generate(countertop_synth::scene::Preset::Small, 0);
    let scene = countertop_synth::to_scene(&synth[si]);
    let fusion = FusionParams { voxel_size_m: 0.01, max_depth_m: 4.0, pixel_stride: 2 };
    let (cloud, _) = fuse(&scene.frames, &fusion, |_| ())?;
    let registry = countertop_runner::builtin_registry();
    let planes = registry.plane_detectors.build("planes", &exp["planes"])?.plugin;
    let clusterer = registry.clusterers.build("clusterer", &exp["clusterer"])?.plugin;
    let ctx = Context::new(1);
    let found = planes.detect(&cloud, &ctx)?;
    println!(
        "{} points, {} planes: {:?}",
        cloud.len(),
        found.len(),
        found.iter().map(|p| p.inliers.len()).collect::<Vec<_>>()
    );
    let params = ClusterProposalParams {
        depth_edges: None,
        removal_fractions: vec![0.5, 0.33, 0.25, 0.15, 0.1],
        radii_m: std::env::var("RADII")
            .map(|v| v.split(',').map(|x| x.parse().unwrap_or(0.05)).collect())
            .unwrap_or_else(|_| vec![0.03, 0.05, 0.08, 0.12, 0.16]),
        min_cluster_points: 30,
        max_cluster_points: 200_000,
        max_extent_m: 0.6,
        cuboid_min_fraction: 0.9,
        duplicate_iou: 0.9,
        component_links_m: std::env::var("LINKS")
            .map(|v| v.split(',').map(|x| x.parse().unwrap_or(0.012)).collect())
            .unwrap_or_default(),
        grouping: std::env::var("GROUPING").ok().map(|_| countertop_pipeline::proposals::GroupingParams {
            adjacency_m: std::env::var("ADJ").map(|v| v.parse().unwrap_or(0.012)).unwrap_or(0.012),
            max_extent_m: 0.6,
            colour_weight: 1.0,
        }),
    };
    let props = cluster_proposals(&cloud, &found, clusterer.as_ref(), &params, &ctx)?;
    println!("{} 3D proposals", props.len());
    let gt = scene.ground_truth.as_ref().ok_or_else(|| anyhow::anyhow!("no gt"))?;
    for o in &gt.objects {
        if o.instance != inst {
            continue;
        }
        let c = Cuboid::bounding(o.segment_in_world_m.iter().copied()).ok_or_else(|| anyhow::anyhow!("empty"))?;
        println!("object {} {}: gt cuboid {:?} size {:?}", o.instance, scene.classes.name(o.class), c, c.size_m());
        // Fused points inside the GT cuboid (dilated 1 cm) = the object's points in the cloud.
        let d = Cuboid::new(c.min_m.map(|v| v - 0.01), c.max_m.map(|v| v + 0.01));
        let obj: std::collections::HashSet<u32> =
            (0..cloud.len() as u32).filter(|&i| d.contains(cloud.positions_m[i as usize])).collect();
        println!("fused points in gt cuboid: {}", obj.len());
        for (pi, p) in found.iter().enumerate() {
            let n = p.inliers.iter().filter(|i| obj.contains(i)).count();
            if n > 0 {
                println!(
                    "  plane {pi} ({} inliers, n {:?} d {:.3}) takes {n} object points",
                    p.inliers.len(),
                    p.normal,
                    p.distance_m
                );
            }
        }
        let mut scored: Vec<(f32, usize, f32, f32)> = props
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let inter = p.point_indices.iter().filter(|i| obj.contains(i)).count() as f32;
                let prec = inter / p.point_indices.len() as f32;
                let rec = inter / obj.len().max(1) as f32;
                (p.cuboid.iou(&c), k, prec, rec)
            })
            .collect();
        scored.sort_by(|a, b| b.0.total_cmp(&a.0));
        for (iou, k, prec, rec) in scored.iter().take(8) {
            let p = &props[*k];
            println!(
                "  #{k} iou3d {iou:.2} precision {prec:.2} recall {rec:.2} n {} level {} r {} size {:?}",
                p.point_indices.len(),
                p.origin.planes_removed_fraction,
                p.origin.radius_m,
                p.cuboid.size_m()
            );
        }
        let pc = PointCloud::from_positions(vec![]);
        let _ = pc;
    }
    Ok(())
}
