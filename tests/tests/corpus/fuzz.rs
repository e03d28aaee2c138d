//! Fuzz targets, one per reader: inputs are the corpus's files of that reader, changed by a
//! few structure-aware mutations (a number token replaced by NaN, 1e300, 2^64, -1, ...; an
//! 8-byte word of a binary file set to a huge count or a NaN; bytes flipped, inserted, cut or
//! copied), generated and shrunk by proptest (stable Rust; cargo-fuzz needs nightly, and the
//! corpus's seeds plus these mutations reach what coverage guidance would start from).
//!
//! Each input must give, within a second: an error naming the file, or a value with no NaN
//! or infinity in it (for the readers of poses, cameras, points, boxes and masks). A panic, a
//! slow input or a silent non-finite value fails the target with the smallest input proptest
//! finds, written to `target/tmp/fuzz-failures/<reader>.<ext>` to become a corpus case.
//!
//! CI runs each target for `COUNTERTOP_FUZZ_SECS` seconds (default 3: about a minute for
//! all); a long run is `COUNTERTOP_FUZZ_SECS=600 cargo test -p countertop-tests --test corpus
//! fuzz -- --nocapture --test-threads 2`, which prints the executions per target.
//! `COUNTERTOP_FUZZ_SEED` (default 0) picks another deterministic sequence.

use super::{read_value, workspace_corpus};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Values that broke readers before, as text tokens.
const NASTY_TOKENS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e300",
    "-1e300",
    "1e-300",
    "0",
    "-0",
    "-1",
    "2",
    "0.5",
    "1e30",
    "4294967297",
    "18446744073709551616",
    "9223372036854775807",
    "-9223372036854775808",
    "",
    "\"\"",
    "#",
    "\r\n",
    "[",
    "]",
    "<",
    ">",
    "{",
    "=",
    "..",
    "/etc/passwd",
    "../../x",
    "\u{0}",
    "é",
];

/// ... and as little-endian binary words.
const NASTY_WORDS: &[u64] = &[
    0,
    1,
    u64::MAX,
    1 << 62,
    1 << 31,
    u32::MAX as u64,
    0x7FF8_0000_0000_0000, // f64 NaN
    0x7FF0_0000_0000_0000, // f64 inf
    0x7FEF_FFFF_FFFF_FFFF, // f64 max
    0x7FC0_0000,           // f32 NaN (low half)
];

/// A position in the input, as a fraction of its length (`p / 2^64`): shrinks towards the start.
type Pos = u64;

#[derive(Debug, Clone)]
enum Mutation {
    FlipBit(Pos, u8),
    SetByte(Pos, u8),
    Insert(Pos, Vec<u8>),
    Delete(Pos, usize),
    Truncate(Pos),
    Duplicate(Pos, usize),
    Token(Pos, usize),
    Word(Pos, usize, bool),
    Splice(Pos, Pos, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        1 => (any::<u64>(), 0u8..8).prop_map(|(i, b)| Mutation::FlipBit(i, b)),
        1 => (any::<u64>(), any::<u8>()).prop_map(|(i, b)| Mutation::SetByte(i, b)),
        1 => (any::<u64>(), prop::collection::vec(any::<u8>(), 1..16)).prop_map(|(i, v)| Mutation::Insert(i, v)),
        1 => (any::<u64>(), 1usize..64).prop_map(|(i, n)| Mutation::Delete(i, n)),
        1 => any::<u64>().prop_map(Mutation::Truncate),
        1 => (any::<u64>(), 1usize..64).prop_map(|(i, n)| Mutation::Duplicate(i, n)),
        3 => (any::<u64>(), 0..NASTY_TOKENS.len()).prop_map(|(i, k)| Mutation::Token(i, k)),
        2 => (any::<u64>(), 0..NASTY_WORDS.len(), any::<bool>()).prop_map(|(i, k, w)| Mutation::Word(i, k, w)),
        1 => (any::<u64>(), any::<u64>(), 1usize..64).prop_map(|(a, b, n)| Mutation::Splice(a, b, n)),
    ]
}

/// Byte ranges of the whitespace-separated tokens of `data`.
fn tokens(data: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, b) in data.iter().enumerate() {
        let sep = b.is_ascii_whitespace() || matches!(b, b',' | b'[' | b']' | b'<' | b'>' | b'=');
        match (sep, start) {
            (false, None) => start = Some(i),
            (true, Some(s)) => {
                out.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, data.len()));
    }
    out
}

fn apply(mut data: Vec<u8>, m: &Mutation) -> Vec<u8> {
    let at = |p: &Pos, len: usize| ((u128::from(*p) * len as u128) >> 64) as usize;
    match m {
        Mutation::FlipBit(i, b) if !data.is_empty() => {
            let k = at(i, data.len());
            data[k] ^= 1 << b;
        }
        Mutation::SetByte(i, v) if !data.is_empty() => {
            let k = at(i, data.len());
            data[k] = *v;
        }
        Mutation::Insert(i, v) => {
            let k = at(i, data.len() + 1);
            data.splice(k..k, v.iter().copied());
        }
        Mutation::Delete(i, n) if !data.is_empty() => {
            let k = at(i, data.len());
            data.drain(k..(k + n).min(data.len()));
        }
        Mutation::Truncate(i) => data.truncate(at(i, data.len() + 1)),
        Mutation::Duplicate(i, n) if !data.is_empty() => {
            let k = at(i, data.len());
            let piece = data[k..(k + n).min(data.len())].to_vec();
            data.splice(k..k, piece);
        }
        Mutation::Token(i, t) => {
            let toks = tokens(&data);
            if !toks.is_empty() {
                let (s, e) = toks[at(i, toks.len())];
                data.splice(s..e, NASTY_TOKENS[*t].bytes());
            }
        }
        Mutation::Word(i, w, wide) => {
            let v = NASTY_WORDS[*w];
            let bytes: Vec<u8> = if *wide { v.to_le_bytes().to_vec() } else { (v as u32).to_le_bytes().to_vec() };
            if data.len() >= bytes.len() {
                let k = at(i, data.len() - bytes.len() + 1);
                data[k..k + bytes.len()].copy_from_slice(&bytes);
            }
        }
        Mutation::Splice(a, b, n) if !data.is_empty() => {
            let from = at(a, data.len());
            let piece = data[from..(from + n).min(data.len())].to_vec();
            let to = at(b, data.len() + 1);
            data.splice(to..to, piece);
        }
        _ => {}
    }
    data.truncate(1 << 20);
    data
}

/// A reader under fuzzing: its corpus files are the seeds.
struct Target {
    reader: &'static str,
    /// The file name inputs are written under (some readers look at the extension).
    file: &'static str,
    /// Whether an accepted value must hold only finite numbers.
    finite: bool,
}

const TARGETS: &[Target] = &[
    Target { reader: "colmap_cameras_txt", file: "cameras.txt", finite: true },
    Target { reader: "colmap_images_txt", file: "images.txt", finite: true },
    Target { reader: "colmap_points_txt", file: "points3D.txt", finite: true },
    Target { reader: "colmap_cameras_bin", file: "cameras.bin", finite: true },
    Target { reader: "colmap_images_bin", file: "images.bin", finite: true },
    Target { reader: "colmap_points_bin", file: "points3D.bin", finite: true },
    Target { reader: "ply", file: "cloud.ply", finite: true },
    Target { reader: "mat", file: "file.mat", finite: false },
    Target { reader: "gmu_poses", file: "scene_1_reconstruct_info_frame_sort.mat", finite: true },
    Target { reader: "washington_v1_boxes", file: "table_1.mat", finite: true },
    Target { reader: "gmu_boxes", file: "scene_1_bboxes.mat", finite: true },
    Target { reader: "voc", file: "rgb_1.xml", finite: true },
    Target { reader: "calib", file: "calib_color.yaml", finite: true },
    Target { reader: "tum_trajectory", file: "groundtruth.txt", finite: true },
    Target { reader: "tum_list", file: "rgb.txt", finite: true },
    Target { reader: "redwood_log", file: "trajectory.log", finite: true },
    Target { reader: "gmu_scale", file: "scales.txt", finite: true },
    Target { reader: "pbm", file: "mask.pbm", finite: true },
    Target { reader: "depth_image", file: "depth.safetensors", finite: false },
    Target { reader: "experiment", file: "experiment.toml", finite: false },
];

/// The numbers in a `{:?}` rendering that are not finite (text in quotes is skipped: a name
/// may say "inf").
fn non_finite(debug: &str) -> Option<String> {
    let mut outside = String::with_capacity(debug.len());
    let (mut quoted, mut escaped) = (false, false);
    for c in debug.chars() {
        match (quoted, escaped, c) {
            (true, false, '\\') => escaped = true,
            (true, true, _) => escaped = false,
            (_, false, '"') => {
                quoted = !quoted;
                outside.push(' ');
            }
            (false, _, c) => outside.push(c),
            _ => {}
        }
    }
    outside
        .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '-'))
        .find(|t| matches!(*t, "NaN" | "inf" | "-inf"))
        .map(str::to_string)
}

fn seeds(reader: &str) -> Vec<Vec<u8>> {
    let root = workspace_corpus();
    super::manifest(&root)
        .case
        .iter()
        .filter(|c| c.reader == reader && root.join(&c.path).is_file())
        .map(|c| std::fs::read(root.join(&c.path)).expect("corpus file"))
        .collect()
}

/// Runs one target for `secs` seconds; returns the number of inputs tried.
fn fuzz(t: &Target, secs: f64) -> u64 {
    let seeds = seeds(t.reader);
    assert!(!seeds.is_empty(), "{}: no corpus files to start from", t.reader);
    let strategy = (0..seeds.len(), prop::collection::vec(mutation(), 1..6))
        .prop_map(move |(k, ms)| ms.iter().fold(seeds[k].clone(), apply));
    let seed: u64 = std::env::var("COUNTERTOP_FUZZ_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0);
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    for (i, b) in t.reader.bytes().enumerate() {
        key[8 + i % 24] ^= b;
    }
    let config = Config { failure_persistence: None, max_shrink_iters: 2000, ..Config::default() };
    let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &key));
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join(t.file);
    let deadline = Instant::now() + Duration::from_secs_f64(secs);
    let mut tried = 0u64;
    while Instant::now() < deadline {
        let tree = strategy.new_tree(&mut runner).expect("an input");
        let result = runner.run_one(tree, |input| check(t, &path, &input));
        tried += 1;
        if let Err(e) = result {
            let (why, input) = match e {
                proptest::test_runner::TestError::Fail(why, input) => (why.to_string(), input),
                abort => (abort.to_string(), Vec::new()),
            };
            let out = failure_dir().join(format!(
                "{}.{}",
                t.reader,
                Path::new(t.file).extension().and_then(|x| x.to_str()).unwrap_or("bin")
            ));
            std::fs::create_dir_all(failure_dir()).expect("mkdir");
            std::fs::write(&out, &input).expect("write the failing input");
            panic!("{}: after {tried} inputs: {why}\nthe smallest failing input is in {}", t.reader, out.display());
        }
    }
    tried
}

fn failure_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("fuzz-failures")
}

fn check(t: &Target, path: &Path, input: &[u8]) -> Result<(), TestCaseError> {
    std::fs::write(path, input).map_err(|e| TestCaseError::fail(format!("cannot write the input: {e}")))?;
    let started = Instant::now();
    let result = read_value(t.reader, path);
    let took = started.elapsed();
    if took > Duration::from_secs(1) {
        return Err(TestCaseError::fail(format!("took {:.1} s", took.as_secs_f64())));
    }
    match result {
        Err(e) if !e.contains(t.file) => Err(TestCaseError::fail(format!("the error does not name the file: {e}"))),
        Err(_) => Ok(()),
        Ok(r) if t.finite => match non_finite(&r.value) {
            Some(v) => Err(TestCaseError::fail(format!("accepted a value with {v} in it: {}", r.value))),
            None => Ok(()),
        },
        Ok(_) => Ok(()),
    }
}

fn budget() -> f64 {
    std::env::var("COUNTERTOP_FUZZ_SECS").ok().and_then(|s| s.parse().ok()).unwrap_or(3.0)
}

fn run_target(reader: &str) {
    let t = TARGETS.iter().find(|t| t.reader == reader).expect("a target");
    let secs = budget();
    let tried = fuzz(t, secs);
    println!("fuzz {reader}: {tried} inputs in {secs} s, nothing found");
    assert!(tried > 0, "{reader}: no input was tried");
}

macro_rules! targets {
    ($($name:ident),* $(,)?) => {
        $(
            #[test]
            fn $name() {
                run_target(stringify!($name));
            }
        )*
        /// Every target has a test (a target added to TARGETS without one would never run).
        #[test]
        fn every_target_has_a_test() {
            let tests = [$(stringify!($name)),*];
            for t in TARGETS {
                assert!(tests.contains(&t.reader), "fuzz target {} has no test", t.reader);
            }
        }
    };
}

mod fuzz_targets {
    use super::TARGETS;
    use super::run_target;
    targets!(
        colmap_cameras_txt,
        colmap_images_txt,
        colmap_points_txt,
        colmap_cameras_bin,
        colmap_images_bin,
        colmap_points_bin,
        ply,
        mat,
        gmu_poses,
        washington_v1_boxes,
        gmu_boxes,
        voc,
        calib,
        tum_trajectory,
        tum_list,
        redwood_log,
        gmu_scale,
        pbm,
        depth_image,
        experiment,
    );
}

#[test]
fn mutations_change_what_they_say() {
    let good = b"1 PINHOLE 640 480".to_vec();
    assert_eq!(apply(good.clone(), &Mutation::Truncate(0)), b"");
    let t = apply(good.clone(), &Mutation::Token(0, 0));
    assert_eq!(t, b"NaN PINHOLE 640 480");
    assert_eq!(tokens(&good), [(0, 1), (2, 9), (10, 13), (14, 17)]);
    assert_eq!(non_finite("Camera { fx: NaN, name: \"inf\" }").as_deref(), Some("NaN"));
    assert_eq!(non_finite("Camera { fx: 1.0, name: \"inf \\\" inf\" }"), None);
    assert_eq!(non_finite("[1.0, -inf]").as_deref(), Some("-inf"));
}
