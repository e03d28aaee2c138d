//! PCL's Point Cloud Data files (`.pcd`, versions 0.5 to 0.7): `ascii`, `binary` and
//! `binary_compressed` (LZF) data, any fields; `x y z` and colour (`rgb` as a packed float,
//! or `rgba` as a packed unsigned) are what countertop uses. An organized cloud from a
//! depth sensor (`HEIGHT` > 1, one point per pixel) is an RGB-D frame: its depth image is the
//! points' `z` in the sensor frame and its pinhole intrinsics are recovered from the grid
//! ([`PcdCloud::recover_intrinsics`]) when none are given.
//!
//! The format (pointclouds.org, "The PCD (Point Cloud Data) file format"): a text header of
//! `VERSION FIELDS SIZE TYPE COUNT WIDTH HEIGHT VIEWPOINT POINTS DATA` lines (`#` comments),
//! then the data. `binary` stores the points one after the other (each point its fields in
//! order); `binary_compressed` stores the compressed and uncompressed sizes (two
//! little-endian u32) and then LZF-compressed data laid out field by field (all points'
//! first field, then all points' second field, ...).
//!
//! No crate reads PCD (the `pcd-rs` crate has no organized-cloud or intrinsics handling and
//! would still need the checks below), so the reader is ours; LZF comes from the `lzf` crate.

use crate::{CoreError, DepthImage, Intrinsics, Rgb8Image};
use std::borrow::Cow;
use std::path::{Path, PathBuf};

/// The largest number of points accepted (a 4K organized cloud is 8.3 million): a header
/// claiming more is refused before anything is allocated.
pub const MAX_POINTS: u64 = 50_000_000;

/// LZF cannot expand data by more than this factor (a 3-byte back reference covers at most
/// 264 bytes): a `binary_compressed` header claiming more is corrupt, and refused before its
/// buffer is allocated.
const LZF_MAX_RATIO: u64 = 100;

/// How the point data is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PcdData {
    /// Whitespace-separated text, a point per line.
    Ascii,
    /// Little-endian binary, point after point.
    Binary,
    /// LZF-compressed, field after field.
    BinaryCompressed,
}

impl PcdData {
    /// The keyword on the `DATA` line.
    pub fn keyword(self) -> &'static str {
        match self {
            PcdData::Ascii => "ascii",
            PcdData::Binary => "binary",
            PcdData::BinaryCompressed => "binary_compressed",
        }
    }
}

/// One field of a PCD point: its name, element size in bytes, type (`F`, `U` or `I`) and
/// element count.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PcdField {
    /// `x`, `rgb`, `normal_x`, ...
    pub name: String,
    /// Bytes per element (1, 2, 4 or 8).
    pub size: usize,
    /// `F` (float), `U` (unsigned) or `I` (signed).
    pub kind: char,
    /// Elements per point.
    pub count: usize,
}

impl PcdField {
    fn bytes(&self) -> usize {
        self.size * self.count
    }
}

/// A PCD header.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdHeader {
    /// The `VERSION` value (`0.7`, `.7`, ...), as written.
    pub version: String,
    /// The fields, in file order.
    pub fields: Vec<PcdField>,
    /// Points per row (the whole cloud when unorganized).
    pub width: u64,
    /// Rows (1 when unorganized).
    pub height: u64,
    /// Sensor pose in the cloud's frame: translation `tx ty tz` and quaternion `qw qx qy qz`.
    pub viewpoint: [f64; 7],
    /// How the data is stored.
    pub data: PcdData,
}

impl PcdHeader {
    /// The `FIELDS` line's names, space-separated (for messages).
    fn field_names(&self) -> String {
        self.fields.iter().map(|f| f.name.as_str()).collect::<Vec<_>>().join(" ")
    }

    /// The number of points (`WIDTH * HEIGHT`).
    pub fn points(&self) -> u64 {
        self.width * self.height
    }

    /// Bytes per point.
    pub fn point_bytes(&self) -> usize {
        self.fields.iter().map(PcdField::bytes).sum()
    }

    fn field(&self, name: &str) -> Option<(usize, &PcdField)> {
        self.fields.iter().enumerate().find(|(_, f)| f.name == name)
    }
}

/// A cloud read from a PCD file: positions (NaN where the sensor saw nothing) and colours.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdCloud {
    /// The file it came from (for messages).
    pub path: PathBuf,
    /// Its header.
    pub header: PcdHeader,
    /// `x y z` per point, in the cloud's frame, metres.
    pub positions: Vec<[f32; 3]>,
    /// Colour per point, when the file has an `rgb` or `rgba` field.
    pub colors: Option<Vec<[u8; 3]>>,
}

fn err(path: &Path, message: impl Into<String>) -> CoreError {
    CoreError::Format { path: path.to_owned(), message: message.into() }
}

/// Read a PCD file.
pub fn read(path: &Path) -> Result<PcdCloud, CoreError> {
    crate::deps::note(path);
    let bytes = std::fs::read(path).map_err(|e| err(path, format!("cannot read: {e}")))?;
    parse(&bytes, path)
}

/// Parse PCD bytes; `path` is for messages.
pub fn parse(bytes: &[u8], path: &Path) -> Result<PcdCloud, CoreError> {
    let (header, data_at) = parse_header(bytes, path)?;
    let n = header.points() as usize;
    let body = &bytes[data_at..];
    let columns = match header.data {
        PcdData::Ascii => ascii_columns(&header, body, path)?,
        PcdData::Binary => {
            let need = n * header.point_bytes();
            if body.len() < need {
                return Err(err(
                    path,
                    format!(
                        "DATA binary: {} points of {} bytes need {need} bytes, the file has {} after its header \
                         (truncated)",
                        n,
                        header.point_bytes(),
                        body.len()
                    ),
                ));
            }
            binary_columns(&header, &body[..need], false)
        }
        PcdData::BinaryCompressed => {
            if body.len() < 8 {
                return Err(err(path, "DATA binary_compressed: the two size fields after the header are missing"));
            }
            let compressed = u32::from_le_bytes(le(&body[0..4])) as usize;
            let uncompressed = u32::from_le_bytes(le(&body[4..8])) as usize;
            let need = n * header.point_bytes();
            if uncompressed != need {
                return Err(err(
                    path,
                    format!(
                        "DATA binary_compressed: uncompressed size {uncompressed} bytes, expected {need} ({n} points \
                         of {} bytes)",
                        header.point_bytes()
                    ),
                ));
            }
            if 8 + compressed > body.len() {
                return Err(err(
                    path,
                    format!(
                        "DATA binary_compressed: compressed size {compressed} bytes, the file has {} after the size \
                         fields (truncated)",
                        body.len() - 8
                    ),
                ));
            }
            if (uncompressed as u64) > (compressed as u64) * LZF_MAX_RATIO + 64 {
                return Err(err(
                    path,
                    format!(
                        "DATA binary_compressed: {compressed} compressed bytes cannot hold {uncompressed} (LZF expands \
                         at most {LZF_MAX_RATIO}x); the header or size fields are corrupt"
                    ),
                ));
            }
            let raw = if uncompressed == 0 {
                Vec::new()
            } else {
                lzf::decompress(&body[8..8 + compressed], uncompressed).map_err(|e| {
                    err(path, format!("DATA binary_compressed: the LZF data does not decompress ({e:?})"))
                })?
            };
            if raw.len() != uncompressed {
                return Err(err(
                    path,
                    format!("DATA binary_compressed: decompressed to {} bytes, expected {uncompressed}", raw.len()),
                ));
            }
            binary_columns(&header, &raw, true)
        }
    };
    to_cloud(header, columns, path)
}

/// Each field's first element per point: its value, and its raw low 32 bits (a packed
/// colour is a float or an unsigned whose bits are the colour).
struct Column {
    values: Vec<f64>,
    bits: Vec<u32>,
}

fn parse_header(bytes: &[u8], path: &Path) -> Result<(PcdHeader, usize), CoreError> {
    let mut at = 0usize;
    let mut version = None;
    let mut names: Option<Vec<String>> = None;
    let mut sizes: Option<Vec<usize>> = None;
    let mut kinds: Option<Vec<char>> = None;
    let mut counts: Option<Vec<usize>> = None;
    let (mut width, mut height, mut points) = (None, None, None);
    let mut viewpoint = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    let mut line_no = 0;
    loop {
        if at >= bytes.len() {
            return Err(err(path, "the header has no DATA line (not a PCD file, or truncated)"));
        }
        let end = bytes[at..].iter().position(|&b| b == b'\n').map_or(bytes.len(), |k| at + k);
        let raw = &bytes[at..end];
        at = (end + 1).min(bytes.len());
        line_no += 1;
        if line_no > 64 {
            return Err(err(path, "no DATA line in the first 64 header lines (not a PCD file)"));
        }
        let line = std::str::from_utf8(raw)
            .map_err(|_| err(path, format!("header line {line_no} is not text (not a PCD file)")))?
            .trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut words = line.split_whitespace();
        let key = words.next().unwrap_or_default();
        let rest: Vec<&str> = words.collect();
        let bad = |what: &str| err(path, format!("header line {line_no} ({key}): {what}, found {:?}", rest.join(" ")));
        let count = |rest: &[&str]| -> Result<u64, CoreError> {
            match rest {
                [v] => v.parse::<u64>().map_err(|_| bad("expected a non-negative integer")),
                _ => Err(bad("expected one integer")),
            }
        };
        match key {
            "VERSION" => version = Some(rest.join(" ")),
            "FIELDS" | "COLUMNS" => names = Some(rest.iter().map(|s| s.to_string()).collect()),
            "SIZE" => {
                let v: Result<Vec<usize>, _> = rest.iter().map(|s| s.parse::<usize>()).collect();
                let v = v.map_err(|_| bad("expected sizes in bytes (1, 2, 4 or 8)"))?;
                if v.iter().any(|s| ![1, 2, 4, 8].contains(s)) {
                    return Err(bad("expected sizes of 1, 2, 4 or 8 bytes"));
                }
                sizes = Some(v);
            }
            "TYPE" => {
                let v: Vec<char> = rest.iter().filter_map(|s| s.chars().next()).collect();
                if v.len() != rest.len() || rest.iter().any(|s| !["F", "U", "I"].contains(s)) {
                    return Err(bad("expected types F, U or I"));
                }
                kinds = Some(v);
            }
            "COUNT" => {
                let v: Result<Vec<usize>, _> = rest.iter().map(|s| s.parse::<usize>()).collect();
                let v = v.map_err(|_| bad("expected element counts"))?;
                if v.iter().any(|&c| c == 0 || c > 4096) {
                    return Err(bad("expected element counts from 1 to 4096"));
                }
                counts = Some(v);
            }
            "WIDTH" => width = Some(count(&rest)?),
            "HEIGHT" => height = Some(count(&rest)?),
            "POINTS" => points = Some(count(&rest)?),
            "VIEWPOINT" => {
                let v: Result<Vec<f64>, _> = rest.iter().map(|s| s.parse::<f64>()).collect();
                match v {
                    Ok(v) if v.len() == 7 && v.iter().all(|x| x.is_finite()) => viewpoint.copy_from_slice(&v),
                    _ => return Err(bad("expected 7 numbers: tx ty tz qw qx qy qz")),
                }
            }
            "DATA" => {
                let data = match rest.as_slice() {
                    ["ascii"] => PcdData::Ascii,
                    ["binary"] => PcdData::Binary,
                    ["binary_compressed"] => PcdData::BinaryCompressed,
                    _ => return Err(bad("expected ascii, binary or binary_compressed")),
                };
                let names = names.ok_or_else(|| err(path, "the header has no FIELDS line"))?;
                let sizes = sizes.ok_or_else(|| err(path, "the header has no SIZE line"))?;
                let kinds = kinds.ok_or_else(|| err(path, "the header has no TYPE line"))?;
                let counts = counts.unwrap_or_else(|| vec![1; names.len()]);
                for (what, len) in [("SIZE", sizes.len()), ("TYPE", kinds.len()), ("COUNT", counts.len())] {
                    if len != names.len() {
                        return Err(err(path, format!("{what} has {len} entries, FIELDS has {}", names.len())));
                    }
                }
                let fields: Vec<PcdField> = (0..names.len())
                    .map(|k| PcdField { name: names[k].clone(), size: sizes[k], kind: kinds[k], count: counts[k] })
                    .collect();
                for f in &fields {
                    if f.kind == 'F' && ![4, 8].contains(&f.size) {
                        return Err(err(path, format!("field {}: type F of size {}, expected 4 or 8", f.name, f.size)));
                    }
                }
                let width = width.ok_or_else(|| err(path, "the header has no WIDTH line"))?;
                let height = height.unwrap_or(1);
                if width.checked_mul(height).is_none_or(|n| n > MAX_POINTS) {
                    return Err(err(
                        path,
                        format!("WIDTH {width} x HEIGHT {height}: more than {MAX_POINTS} points are refused"),
                    ));
                }
                if let Some(p) = points
                    && p != width * height
                {
                    return Err(err(path, format!("POINTS {p} is not WIDTH {width} x HEIGHT {height}")));
                }
                let header = PcdHeader { version: version.unwrap_or_default(), fields, width, height, viewpoint, data };
                return Ok((header, at));
            }
            other => return Err(err(path, format!("header line {line_no}: unknown keyword {other:?}"))),
        }
    }
}

/// The first element of every field, per point, from `data` laid out point by point
/// (`by_field = false`) or field by field.
fn binary_columns(h: &PcdHeader, data: &[u8], by_field: bool) -> Vec<Column> {
    let n = h.points() as usize;
    let stride = h.point_bytes();
    let mut offset = 0;
    let mut out = Vec::with_capacity(h.fields.len());
    for f in &h.fields {
        let mut values = Vec::with_capacity(n);
        let mut bits = Vec::with_capacity(n);
        for p in 0..n {
            let at = if by_field { offset * n + p * f.bytes() } else { p * stride + offset };
            let b = &data[at..at + f.size];
            let (v, raw) = decode(f, b);
            values.push(v);
            bits.push(raw);
        }
        offset += f.bytes();
        out.push(Column { values, bits });
    }
    out
}

/// The first `N` bytes of `b` (callers slice exactly the field's size).
fn le<const N: usize>(b: &[u8]) -> [u8; N] {
    let mut a = [0u8; N];
    a.copy_from_slice(&b[..N]);
    a
}

fn decode(f: &PcdField, b: &[u8]) -> (f64, u32) {
    match (f.kind, f.size) {
        ('F', 4) => {
            let raw = u32::from_le_bytes(le(b));
            (f32::from_bits(raw) as f64, raw)
        }
        ('F', _) => {
            let v = f64::from_le_bytes(le(b));
            (v, v as u32)
        }
        ('U', 1) => (b[0] as f64, b[0] as u32),
        ('U', 2) => {
            let v = u16::from_le_bytes(le(b));
            (v as f64, v as u32)
        }
        ('U', 4) => {
            let v = u32::from_le_bytes(le(b));
            (v as f64, v)
        }
        ('U', _) => {
            let v = u64::from_le_bytes(le(b));
            (v as f64, v as u32)
        }
        (_, 1) => (b[0] as i8 as f64, b[0] as u32),
        (_, 2) => {
            let v = i16::from_le_bytes(le(b));
            (v as f64, v as u16 as u32)
        }
        (_, 4) => {
            let v = i32::from_le_bytes(le(b));
            (v as f64, v as u32)
        }
        _ => {
            let v = i64::from_le_bytes(le(b));
            (v as f64, v as u32)
        }
    }
}

fn ascii_columns(h: &PcdHeader, body: &[u8], path: &Path) -> Result<Vec<Column>, CoreError> {
    let n = h.points() as usize;
    let text = std::str::from_utf8(body).map_err(|_| err(path, "DATA ascii: the data is not text"))?;
    let per_point: usize = h.fields.iter().map(|f| f.count).sum();
    // Capacity from what the file holds, not what the header claims.
    let cap = n.min(text.len() / (2 * per_point).max(1) + 1);
    let mut cols: Vec<Column> =
        h.fields.iter().map(|_| Column { values: Vec::with_capacity(cap), bits: Vec::with_capacity(cap) }).collect();
    let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
    for p in 0..n {
        let line = lines.next().ok_or_else(|| {
            err(path, format!("DATA ascii: {p} points of the {n} the header gives (WIDTH x HEIGHT); truncated"))
        })?;
        let words: Vec<&str> = line.split_whitespace().collect();
        if words.len() != per_point {
            return Err(err(
                path,
                format!("DATA ascii: point {p} has {} values, the fields give {per_point}", words.len()),
            ));
        }
        let mut w = 0;
        for (f, col) in h.fields.iter().zip(cols.iter_mut()) {
            let word = words[w];
            w += f.count;
            let (v, raw) = match f.kind {
                'F' => {
                    let v = parse_float(word).ok_or_else(|| {
                        err(path, format!("DATA ascii: point {p}, field {}: {word:?} is not a number", f.name))
                    })?;
                    (v, (v as f32).to_bits())
                }
                _ => {
                    let v = word.parse::<i64>().map_err(|_| {
                        err(path, format!("DATA ascii: point {p}, field {}: {word:?} is not an integer", f.name))
                    })?;
                    (v as f64, v as u32)
                }
            };
            col.values.push(v);
            col.bits.push(raw);
        }
    }
    Ok(cols)
}

/// PCL writes `nan` for missing points; Rust's parser also takes `NaN`, `inf`.
fn parse_float(w: &str) -> Option<f64> {
    w.parse::<f64>().ok().or_else(|| w.eq_ignore_ascii_case("nan").then_some(f64::NAN))
}

fn to_cloud(header: PcdHeader, cols: Vec<Column>, path: &Path) -> Result<PcdCloud, CoreError> {
    let axis = |name: &str| {
        header.field(name).map(|(k, _)| k).ok_or_else(|| {
            err(path, format!("FIELDS {}: no field {name:?}; countertop needs x y z", header.field_names()))
        })
    };
    let (x, y, z) = (axis("x")?, axis("y")?, axis("z")?);
    let n = header.points() as usize;
    let positions =
        (0..n).map(|p| [cols[x].values[p] as f32, cols[y].values[p] as f32, cols[z].values[p] as f32]).collect();
    let color = header.field("rgb").or_else(|| header.field("rgba"));
    let colors = match color {
        None => None,
        Some((k, f)) if f.size == 4 => Some(
            cols[k]
                .bits
                .iter()
                .map(|&v| [((v >> 16) & 0xFF) as u8, ((v >> 8) & 0xFF) as u8, (v & 0xFF) as u8])
                .collect(),
        ),
        Some((_, f)) => {
            return Err(err(path, format!("field {}: size {}, expected 4 (packed 8-bit colour)", f.name, f.size)));
        }
    };
    Ok(PcdCloud { path: path.to_owned(), header, positions, colors })
}

fn valid_count(pts: &[[f32; 3]]) -> usize {
    pts.iter().filter(|p| p.iter().all(|v| v.is_finite())).count()
}

/// Whether a sensor-frame point is a measurement: finite, in front of the sensor.
fn measured(p: &[f32; 3]) -> bool {
    p[2] > 0.0 && p.iter().all(|v| v.is_finite())
}

/// How far (RMS, pixels) the organized grid may be from a pinhole projection for the
/// recovered intrinsics to be used: a cloud that was resampled, filtered into another frame
/// or built by stereo matching on another grid is not a depth image.
pub const MAX_GRID_RESIDUAL_PX: f64 = 0.5;

impl PcdCloud {
    /// Whether the cloud is organized (one point per pixel of a `WIDTH x HEIGHT` image).
    pub fn is_organized(&self) -> bool {
        self.header.height > 1
    }

    /// The positions in the sensor's frame: as stored, unless the stored points do not face
    /// the sensor (most have z <= 0) and undoing the `VIEWPOINT` pose makes more of them do.
    /// PCL's OpenNI grabber wrote a viewpoint rotated 180 degrees about x on clouds it stored
    /// in the camera's own optical frame (`office1.pcd` of PCL's test data), so the viewpoint
    /// cannot be applied blindly.
    pub fn sensor_positions(&self) -> Cow<'_, [[f32; 3]]> {
        let [tx, ty, tz, qw, qx, qy, qz] = self.header.viewpoint;
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw, qx, qy, qz));
        let inv = nalgebra::Isometry3::from_parts(nalgebra::Translation3::new(tx, ty, tz), q).inverse();
        let facing = |pts: &[[f32; 3]]| pts.iter().filter(|p| p[2].is_finite() && p[2] > 0.0).count();
        if inv == nalgebra::Isometry3::identity() || 2 * facing(&self.positions) > valid_count(&self.positions) {
            return Cow::Borrowed(&self.positions);
        }
        let undone: Vec<[f32; 3]> = self
            .positions
            .iter()
            .map(|p| {
                let v = inv * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                [v.x as f32, v.y as f32, v.z as f32]
            })
            .collect();
        if facing(&undone) > facing(&self.positions) { Cow::Owned(undone) } else { Cow::Borrowed(&self.positions) }
    }

    fn organized(&self) -> Result<(u32, u32), CoreError> {
        if !self.is_organized() || self.header.width > 100_000 || self.header.height > 100_000 {
            return Err(err(
                &self.path,
                format!(
                    "WIDTH {} HEIGHT {}: not an organized cloud (an image-shaped grid, HEIGHT > 1), so it is not an \
                     RGB-D frame",
                    self.header.width, self.header.height
                ),
            ));
        }
        Ok((self.header.width as u32, self.header.height as u32))
    }

    /// The pinhole intrinsics under which pixel `(i, j)` of the grid sees point `v*W+u`'s
    /// direction: `i = fx x/z + cx`, `j = fy y/z + cy`, fitted by least squares over the
    /// valid points. Refused when fewer than 100 points are valid or the fit is further than
    /// [`MAX_GRID_RESIDUAL_PX`] from the grid (give the intrinsics then).
    pub fn recover_intrinsics(&self) -> Result<Intrinsics, CoreError> {
        let (w, h) = self.organized()?;
        let pts = self.sensor_positions();
        // Sums for the two 1-D regressions (pixel on normalised coordinate).
        let mut sx = [0.0f64; 5];
        let mut sy = [0.0f64; 5];
        let mut valid = 0usize;
        for (k, p) in pts.iter().enumerate().filter(|(_, p)| measured(p)) {
            let z = p[2] as f64;
            valid += 1;
            let (i, j) = ((k % w as usize) as f64, (k / w as usize) as f64);
            for (s, (a, b)) in [(&mut sx, (p[0] as f64 / z, i)), (&mut sy, (p[1] as f64 / z, j))] {
                s[0] += 1.0;
                s[1] += a;
                s[2] += b;
                s[3] += a * a;
                s[4] += a * b;
            }
        }
        if valid < 100 {
            return Err(err(&self.path, format!("{valid} valid points: too few to recover the camera's intrinsics")));
        }
        let fit = |s: [f64; 5]| {
            let d = s[0] * s[3] - s[1] * s[1];
            let f = (s[0] * s[4] - s[1] * s[2]) / d;
            (f, (s[2] - f * s[1]) / s[0])
        };
        let ((fx, cx), (fy, cy)) = (fit(sx), fit(sy));
        let k = Intrinsics::pinhole(w, h, fx, fy, cx, cy);
        k.validate().map_err(|m| {
            err(&self.path, format!("the organized grid is not a pinhole camera's ({m}): give the intrinsics"))
        })?;
        let mut sq = 0.0;
        for (idx, p) in pts.iter().enumerate().filter(|(_, p)| measured(p)) {
            let z = p[2] as f64;
            let (i, j) = ((idx % w as usize) as f64, (idx / w as usize) as f64);
            let di = fx * p[0] as f64 / z + cx - i;
            let dj = fy * p[1] as f64 / z + cy - j;
            sq += di * di + dj * dj;
        }
        let rms = (sq / valid as f64).sqrt();
        if rms > MAX_GRID_RESIDUAL_PX {
            return Err(err(
                &self.path,
                format!(
                    "the organized grid is {rms:.2} px RMS from a pinhole camera (fx {fx:.1} fy {fy:.1} cx {cx:.1} cy \
                     {cy:.1}); at most {MAX_GRID_RESIDUAL_PX} px is taken as a depth image: give the intrinsics"
                ),
            ));
        }
        Ok(k)
    }

    /// The depth image: each grid point's sensor-frame `z`, 0 where it is missing.
    pub fn depth_image(&self) -> Result<DepthImage, CoreError> {
        let (w, h) = self.organized()?;
        let depth_m = self.sensor_positions().iter().map(|p| if measured(p) { p[2] } else { 0.0 }).collect();
        Ok(DepthImage { width: w, height: h, depth_m })
    }

    /// The colour image (the grid's colours; PCL keeps colour where depth is missing).
    pub fn color_image(&self) -> Result<Rgb8Image, CoreError> {
        let (w, h) = self.organized()?;
        let colors = self.colors.as_ref().ok_or_else(|| {
            err(&self.path, format!("FIELDS {}: no rgb or rgba field, so no colour image", self.header.field_names()))
        })?;
        Ok(Rgb8Image { width: w, height: h, data: colors.iter().flatten().copied().collect() })
    }
}

/// Write an `x y z rgb` cloud (`rgb` a packed float, as PCL's `PointXYZRGB`) as PCD in
/// `data` encoding; `height` > 1 writes an organized cloud of `positions.len() / height`
/// columns. For tests and for exporting frames to PCL tools.
pub fn write(
    path: &Path,
    positions: &[[f32; 3]],
    colors: &[[u8; 3]],
    height: usize,
    data: PcdData,
) -> Result<(), CoreError> {
    let n = positions.len();
    if colors.len() != n {
        return Err(CoreError::SizeMismatch { what: "pcd colours".into(), expected: n, found: colors.len() });
    }
    if height == 0 || !n.is_multiple_of(height) {
        return Err(CoreError::Invalid(format!("{n} points do not make {height} rows")));
    }
    let packed = |c: [u8; 3]| (c[0] as u32) << 16 | (c[1] as u32) << 8 | c[2] as u32;
    let mut out = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\n\
         COUNT 1 1 1 1\nWIDTH {}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {}\n",
        n / height,
        data.keyword()
    )
    .into_bytes();
    match data {
        PcdData::Ascii => {
            for (p, c) in positions.iter().zip(colors) {
                let f = |v: f32| if v.is_nan() { "nan".to_string() } else { format!("{v}") };
                let rgb = f32::from_bits(packed(*c));
                out.extend(format!("{} {} {} {:e}\n", f(p[0]), f(p[1]), f(p[2]), rgb).into_bytes());
            }
        }
        PcdData::Binary => {
            for (p, c) in positions.iter().zip(colors) {
                for v in p {
                    out.extend(v.to_le_bytes());
                }
                out.extend(packed(*c).to_le_bytes());
            }
        }
        PcdData::BinaryCompressed => {
            let mut raw = Vec::with_capacity(n * 16);
            for k in 0..3 {
                for p in positions {
                    raw.extend(p[k].to_le_bytes());
                }
            }
            for c in colors {
                raw.extend(packed(*c).to_le_bytes());
            }
            let compressed = lzf::compress(&raw).map_err(|e| err(path, format!("LZF compression failed: {e:?}")))?;
            out.extend((compressed.len() as u32).to_le_bytes());
            out.extend((raw.len() as u32).to_le_bytes());
            out.extend(compressed);
        }
    }
    std::fs::write(path, out).map_err(|e| err(path, format!("cannot write: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 40x30 organized grid seen by a known pinhole camera: a slanted plane, NaN holes.
    fn grid() -> (Vec<[f32; 3]>, Vec<[u8; 3]>, Intrinsics) {
        let k = Intrinsics::pinhole(40, 30, 35.0, 36.0, 19.5, 14.0);
        let mut pos = Vec::new();
        let mut col = Vec::new();
        for j in 0..30u32 {
            for i in 0..40u32 {
                if (i + j) % 7 == 0 {
                    pos.push([f32::NAN; 3]);
                } else {
                    let z = 1.0 + 0.01 * i as f64 + 0.02 * j as f64;
                    let p = k.backproject_pixel(i, j, z);
                    pos.push([p[0] as f32, p[1] as f32, p[2] as f32]);
                }
                col.push([(i * 6) as u8, (j * 8) as u8, 200]);
            }
        }
        (pos, col, k)
    }

    #[test]
    fn every_encoding_reads_back_what_was_written_and_recovers_the_camera() {
        let dir = tempfile::tempdir().unwrap();
        let (pos, col, k) = grid();
        for data in [PcdData::Ascii, PcdData::Binary, PcdData::BinaryCompressed] {
            let path = dir.path().join(format!("{}.pcd", data.keyword()));
            write(&path, &pos, &col, 30, data).unwrap();
            let c = read(&path).unwrap();
            assert_eq!(c.header.data, data);
            assert_eq!((c.header.width, c.header.height), (40, 30));
            for (a, b) in c.positions.iter().zip(&pos) {
                for d in 0..3 {
                    assert!(a[d] == b[d] || (a[d].is_nan() && b[d].is_nan()), "{data:?}: {a:?} vs {b:?}");
                }
            }
            assert_eq!(c.colors.as_deref(), Some(&col[..]), "{data:?}");
            let r = c.recover_intrinsics().unwrap();
            for (got, want) in [(r.fx, k.fx), (r.fy, k.fy), (r.cx, k.cx), (r.cy, k.cy)] {
                assert!((got - want).abs() < 1e-3, "{data:?}: {r:?} vs {k:?}");
            }
            let depth = c.depth_image().unwrap();
            assert_eq!(depth.get(0, 0), None, "a NaN point is no depth");
            assert!((depth.get(1, 0).unwrap() - 1.01).abs() < 1e-6);
            assert_eq!(c.color_image().unwrap().get(3, 2), [18, 16, 200]);
        }
    }

    #[test]
    fn a_cloud_that_is_not_a_depth_image_is_refused_for_intrinsics() {
        let dir = tempfile::tempdir().unwrap();
        let (mut pos, col, _) = grid();
        // Shuffle part of the grid: those points no longer sit where their pixels look.
        pos[..600].rotate_left(17);
        let path = dir.path().join("shuffled.pcd");
        write(&path, &pos, &col, 30, PcdData::Binary).unwrap();
        let e = read(&path).unwrap().recover_intrinsics().unwrap_err().to_string();
        assert!(e.contains("shuffled.pcd") && e.contains("px RMS") && e.contains("give the intrinsics"), "{e}");
        // Mirrored: a negative focal length.
        pos.reverse();
        write(&path, &pos, &col, 30, PcdData::Binary).unwrap();
        let e = read(&path).unwrap().recover_intrinsics().unwrap_err().to_string();
        assert!(e.contains("fx = -") && e.contains("give the intrinsics"), "{e}");
        let flat = dir.path().join("flat.pcd");
        write(&flat, &pos, &col, 1, PcdData::Binary).unwrap();
        let e = read(&flat).unwrap().depth_image().unwrap_err().to_string();
        assert!(e.contains("flat.pcd") && e.contains("not an organized cloud"), "{e}");
    }

    #[test]
    fn lying_headers_and_cut_files_are_errors_that_name_the_file_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let (pos, col, _) = grid();
        let good = dir.path().join("good.pcd");
        write(&good, &pos, &col, 30, PcdData::BinaryCompressed).unwrap();
        let bytes = std::fs::read(&good).unwrap();
        let text_end = bytes.windows(23).position(|w| w == b"DATA binary_compressed\n").unwrap() + 23;
        let case = |name: &str, b: Vec<u8>| {
            let p = dir.path().join(name);
            std::fs::write(&p, b).unwrap();
            let e = read(&p).unwrap_err().to_string();
            assert!(e.contains(name), "{e}");
            e
        };
        let head = String::from_utf8(bytes[..text_end].to_vec()).unwrap();
        // A huge claimed size: refused before allocating.
        let huge = head.replace("WIDTH 40\nHEIGHT 30", "WIDTH 4000000\nHEIGHT 300000").replace("POINTS 1200", "");
        let mut b = huge.into_bytes();
        b.extend(&bytes[text_end..]);
        assert!(case("huge.pcd", b).contains("more than"));
        // The uncompressed size field disagrees with the header.
        let mut b = bytes.clone();
        b[text_end + 4..text_end + 8].copy_from_slice(&(1u32 << 31).to_le_bytes());
        assert!(case("size.pcd", b).contains("uncompressed size"));
        // Cut short.
        assert!(case("cut.pcd", bytes[..bytes.len() - 100].to_vec()).contains("truncated"));
        // No z.
        let no_z = String::from_utf8_lossy(&bytes[..text_end]).replace("FIELDS x y z rgb", "FIELDS x y w rgb");
        let mut b = no_z.into_bytes();
        b.extend(&bytes[text_end..]);
        assert!(case("noz.pcd", b).contains("no field \"z\""));
        // A bad TYPE.
        let t = String::from_utf8_lossy(&bytes[..text_end]).replace("TYPE F F F F", "TYPE F F F Q");
        assert!(case("type.pcd", t.into_bytes()).contains("TYPE"));
        // POINTS disagreeing with WIDTH x HEIGHT.
        let t = String::from_utf8_lossy(&bytes[..text_end]).replace("POINTS 1200", "POINTS 1201");
        assert!(case("points.pcd", t.into_bytes()).contains("POINTS 1201"));
        // An ascii file with a short line.
        let asc = dir.path().join("a.pcd");
        write(&asc, &pos, &col, 30, PcdData::Ascii).unwrap();
        let t = std::fs::read_to_string(&asc).unwrap().replacen("nan nan nan ", "nan nan ", 1);
        assert!(case("ascii.pcd", t.into_bytes()).contains("values"));
    }
}
