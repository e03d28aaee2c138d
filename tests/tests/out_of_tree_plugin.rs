//! A plugin written outside the workspace is registered from the user's own code and then
//! chosen by name from a TOML file, exactly like a built-in.

use countertop_core::PointCloud;
use countertop_runner::{RunOptions, builtin_registry, run};
use countertop_traits::{ClusterId, Clusterer, ConfigError, Context, PluginError, factory};
use serde::{Deserialize, Serialize};

/// A deliberately simple clusterer: points fall into cells of a grid of the radius.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridParams {
    #[serde(default = "three")]
    min_points: u64,
}

fn three() -> u64 {
    3
}

struct GridClusterer {
    min_points: usize,
}

impl Clusterer for GridClusterer {
    fn name(&self) -> &str {
        "grid_cells"
    }
    fn cluster(
        &self,
        cloud: &PointCloud,
        radius_m: f32,
        _ctx: &Context,
    ) -> Result<Vec<Option<ClusterId>>, PluginError> {
        if !(radius_m > 0.0) {
            return Err(PluginError::bad_input(self.name(), format!("radius {radius_m}: expected a positive number")));
        }
        let mut ids = std::collections::BTreeMap::new();
        let cells: Vec<[i32; 3]> =
            cloud.positions_m.iter().map(|p| p.map(|v| (v / (4.0 * radius_m)).floor() as i32)).collect();
        let mut count = std::collections::BTreeMap::new();
        for c in &cells {
            *count.entry(*c).or_insert(0usize) += 1;
        }
        Ok(cells
            .iter()
            .map(|c| {
                (count[c] >= self.min_points).then(|| {
                    let n = ids.len() as u32;
                    *ids.entry(*c).or_insert(n)
                })
            })
            .collect())
    }
}

#[test]
fn a_user_registered_clusterer_is_used_by_name() {
    let mut registry = builtin_registry();
    registry.clusterers.register(
        "grid_cells",
        factory(|section, p: GridParams| {
            if p.min_points == 0 {
                return Err(ConfigError::Invalid {
                    field: format!("{section}.min_points"),
                    value: "0".into(),
                    expected: ">= 1".into(),
                });
            }
            Ok(Box::new(GridClusterer { min_points: p.min_points as usize }) as Box<dyn Clusterer>)
        }),
    );
    assert!(registry.clusterers.kinds().contains(&"grid_cells"));
    // The contract every clusterer keeps (CONTRIBUTING.md, step 5).
    countertop_traits::conformance::clusterer(&registry, "grid_cells", &[("min_points = 0", "min_points")]);
    let tmp = tempfile::tempdir().unwrap();
    let exp = tmp.path().join("mine.toml");
    let smoke = std::fs::read_to_string(countertop_tests::workspace().join("experiments/smoke.toml")).unwrap();
    let mut t: toml::Table = toml::from_str(&smoke).unwrap();
    t["experiment"]["name"] = "grid_experiment".into();
    t.insert("clusterer".into(), toml::Value::Table(toml::from_str("kind = \"grid_cells\"\nmin_points = 5").unwrap()));
    std::fs::write(&exp, toml::to_string(&t).unwrap()).unwrap();
    let out =
        run(&registry, &exp, &RunOptions { out: Some(tmp.path().join("run")), quiet: true, ..Default::default() })
            .unwrap();
    let resolved = std::fs::read_to_string(out.dir.join("config.toml")).unwrap();
    assert!(resolved.contains("grid_cells"), "{resolved}");
    assert!(out.results["scenes"][0]["proposals3d"]["multi_view"].as_u64().unwrap() > 0);

    // Its parameters are checked like a built-in's.
    let err = run(
        &registry,
        &exp,
        &RunOptions {
            out: Some(tmp.path().join("run2")),
            overrides: vec!["clusterer.min_points=0".into()],
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("clusterer.min_points"), "{err}");
    let err = run(
        &registry,
        &exp,
        &RunOptions {
            out: Some(tmp.path().join("run3")),
            overrides: vec!["clusterer.min_ponts=2".into()],
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("clusterer.min_ponts"), "{err}");

    // Without registration, the same file names the kinds that exist.
    let err = run(
        &builtin_registry(),
        &exp,
        &RunOptions { out: Some(tmp.path().join("run4")), quiet: true, ..Default::default() },
    )
    .unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("grid_cells") && msg.contains("euclidean"), "{msg}");
}
