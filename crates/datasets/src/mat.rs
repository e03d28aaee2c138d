//! MATLAB MAT-files, version 5 (what MATLAB's `save -v7`, `save -v6` and scipy's `savemat` write):
//! numeric arrays (double, single, every integer width, logical), char arrays (UTF-8, UTF-16,
//! UTF-32 and 8-bit data), cell arrays and struct arrays, nested, compressed (zlib) or not.
//! Little-endian files only; a big-endian file (endian indicator `MI`) is refused with an error
//! that says so. Version 7.3 files are HDF5 and are refused with an error that says to re-save
//! them as version 7 (`save(name, '-v7')` in MATLAB, or read them with h5py and `savemat`).
//!
//! Why not a crate: `matfile` 0.5 reads numeric arrays only (no structs, no cells), and
//! `matrw` 0.1.4, which reads structs, cells and compressed data, unwraps zlib errors (a
//! corrupt compressed variable panics) and sizes its vectors from dimension products read from
//! the file. The GMU Kitchens and Washington files are cells of struct arrays; this reader
//! checks every size field against the bytes that are actually there before using it, limits
//! nesting depth and inflated size, and names the file and byte offset in every error.
//!
//! Sparse arrays, objects and function handles are read as [`MatArray::Unsupported`] (their
//! bytes skipped), so a file holding one still gives its other variables.

use crate::DatasetError;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

/// Deepest nesting of cells and structs accepted (a crafted file could otherwise nest deeply
/// enough to overflow the stack).
const MAX_DEPTH: usize = 64;
/// Largest inflated size of one compressed variable (a guard against zip bombs).
const MAX_INFLATED: u64 = 1 << 30;
/// Largest inflated size of all compressed variables of one file together, unless the
/// environment variable [`MAX_FILE_INFLATED_ENV`] says otherwise: many small compressed
/// elements must not add up to more memory than a per-variable cap allows (the authors'
/// largest `.mat` files inflate to a few MB).
pub const DEFAULT_MAX_FILE_INFLATED: u64 = 1 << 30;
/// The environment variable that sets the per-file inflation cap in bytes.
pub const MAX_FILE_INFLATED_ENV: &str = "COUNTERTOP_MAT_MAX_INFLATED";

/// The per-file inflation cap: [`MAX_FILE_INFLATED_ENV`] when set to a number of bytes, else
/// [`DEFAULT_MAX_FILE_INFLATED`].
fn max_file_inflated(path: &Path) -> Result<u64, DatasetError> {
    match std::env::var(MAX_FILE_INFLATED_ENV) {
        Err(_) => Ok(DEFAULT_MAX_FILE_INFLATED),
        Ok(v) => v.trim().parse().map_err(|_| {
            DatasetError::format(path, None, format!("{MAX_FILE_INFLATED_ENV}={v:?}: expected a number of bytes"))
        }),
    }
}
/// The HDF5 signature (MAT-file v7.3 has it at byte 512).
const HDF5_SIGNATURE: [u8; 8] = [0x89, b'H', b'D', b'F', b'\r', b'\n', 0x1a, b'\n'];

// Data types of MAT-file elements (miINT8 ...).
const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MI_UTF8: u32 = 16;
const MI_UTF16: u32 = 17;
const MI_UTF32: u32 = 18;

/// The values of a numeric array, in MATLAB's column-major order, typed by the array's class.
#[derive(Debug, Clone, PartialEq)]
pub enum MatNumbers {
    /// `double`.
    F64(Vec<f64>),
    /// `single`.
    F32(Vec<f32>),
    /// `int8`.
    I8(Vec<i8>),
    /// `uint8` (also `logical`).
    U8(Vec<u8>),
    /// `int16`.
    I16(Vec<i16>),
    /// `uint16`.
    U16(Vec<u16>),
    /// `int32`.
    I32(Vec<i32>),
    /// `uint32`.
    U32(Vec<u32>),
    /// `int64`.
    I64(Vec<i64>),
    /// `uint64`.
    U64(Vec<u64>),
}

macro_rules! each_numbers {
    ($self:expr, $v:ident => $e:expr) => {
        match $self {
            MatNumbers::F64($v) => $e,
            MatNumbers::F32($v) => $e,
            MatNumbers::I8($v) => $e,
            MatNumbers::U8($v) => $e,
            MatNumbers::I16($v) => $e,
            MatNumbers::U16($v) => $e,
            MatNumbers::I32($v) => $e,
            MatNumbers::U32($v) => $e,
            MatNumbers::I64($v) => $e,
            MatNumbers::U64($v) => $e,
        }
    };
}

impl MatNumbers {
    /// How many values.
    pub fn len(&self) -> usize {
        each_numbers!(self, v => v.len())
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values as `f64` (64-bit integers beyond 2^53 are rounded).
    #[allow(clippy::unnecessary_cast)]
    pub fn to_f64(&self) -> Vec<f64> {
        each_numbers!(self, v => v.iter().map(|x| *x as f64).collect())
    }

    /// MATLAB's name of the class (`double`, `int32`, ...).
    pub fn class_name(&self) -> &'static str {
        match self {
            Self::F64(_) => "double",
            Self::F32(_) => "single",
            Self::I8(_) => "int8",
            Self::U8(_) => "uint8",
            Self::I16(_) => "int16",
            Self::U16(_) => "uint16",
            Self::I32(_) => "int32",
            Self::U32(_) => "uint32",
            Self::I64(_) => "int64",
            Self::U64(_) => "uint64",
        }
    }
}

/// One MATLAB array.
#[derive(Debug, Clone, PartialEq)]
pub enum MatArray {
    /// A numeric or logical array.
    Numeric {
        /// Dimensions (at least two).
        dims: Vec<usize>,
        /// Real parts, column-major.
        real: MatNumbers,
        /// Imaginary parts, for complex arrays.
        imag: Option<MatNumbers>,
        /// Whether the class is `logical` (then `real` is `U8` of 0 and 1).
        logical: bool,
    },
    /// A char array; `chars` in column-major order (for a row, the string in order).
    Char {
        /// Dimensions.
        dims: Vec<usize>,
        /// The characters.
        chars: Vec<char>,
    },
    /// A cell array, items column-major.
    Cell {
        /// Dimensions.
        dims: Vec<usize>,
        /// The items.
        items: Vec<MatArray>,
    },
    /// A struct array: `elements[i][j]` is field `fields[j]` of element `i` (column-major).
    Struct {
        /// Dimensions.
        dims: Vec<usize>,
        /// Field names, in file order.
        fields: Vec<String>,
        /// Per element, one value per field.
        elements: Vec<Vec<MatArray>>,
    },
    /// A class this reader skips (sparse, object, function handle, opaque).
    Unsupported {
        /// What it is.
        class: &'static str,
        /// Dimensions.
        dims: Vec<usize>,
    },
}

impl MatArray {
    /// The dimensions.
    pub fn dims(&self) -> &[usize] {
        match self {
            Self::Numeric { dims, .. }
            | Self::Char { dims, .. }
            | Self::Cell { dims, .. }
            | Self::Struct { dims, .. }
            | Self::Unsupported { dims, .. } => dims,
        }
    }

    /// The number of elements (product of the dimensions).
    pub fn numel(&self) -> usize {
        self.dims().iter().product()
    }

    /// What it is, for messages: `double 3x3`, `struct 1x5`, `char 1x9`, ...
    pub fn describe(&self) -> String {
        let dims: Vec<String> = self.dims().iter().map(|d| d.to_string()).collect();
        let kind = match self {
            Self::Numeric { logical: true, .. } => "logical",
            Self::Numeric { real, .. } => real.class_name(),
            Self::Char { .. } => "char",
            Self::Cell { .. } => "cell",
            Self::Struct { .. } => "struct",
            Self::Unsupported { class, .. } => class,
        };
        format!("{kind} {}", dims.join("x"))
    }

    /// The real values of a numeric array as `f64` (column-major).
    pub fn as_f64s(&self) -> Option<Vec<f64>> {
        match self {
            Self::Numeric { real, .. } => Some(real.to_f64()),
            _ => None,
        }
    }

    /// The value of a numeric array with exactly one element.
    pub fn as_scalar(&self) -> Option<f64> {
        self.as_f64s().filter(|v| v.len() == 1).map(|v| v[0])
    }

    /// The text of a char array that is a row or a column (or empty).
    pub fn as_string(&self) -> Option<String> {
        match self {
            Self::Char { dims, chars } if dims.iter().filter(|d| **d > 1).count() <= 1 => Some(chars.iter().collect()),
            _ => None,
        }
    }

    /// The rows of a 2-D char array (MATLAB pads rows with spaces; they are kept).
    pub fn char_rows(&self) -> Option<Vec<String>> {
        match self {
            Self::Char { dims, chars } if dims.len() == 2 && dims[0] * dims[1] == chars.len() => {
                Some((0..dims[0]).map(|r| (0..dims[1]).map(|c| chars[c * dims[0] + r]).collect()).collect())
            }
            _ => None,
        }
    }

    /// Field `name` of element `index` of a struct array.
    pub fn field(&self, index: usize, name: &str) -> Option<&MatArray> {
        match self {
            Self::Struct { fields, elements, .. } => {
                let j = fields.iter().position(|f| f == name)?;
                elements.get(index)?.get(j)
            }
            _ => None,
        }
    }
}

/// A scalar taken from a struct field by [`records`].
#[derive(Debug, Clone, PartialEq)]
pub enum MatScalar {
    /// A number.
    Num(f64),
    /// Text.
    Text(String),
}

impl MatScalar {
    /// The number, if it is one.
    pub fn num(&self) -> Option<f64> {
        match self {
            Self::Num(v) => Some(*v),
            Self::Text(_) => None,
        }
    }

    /// The text, if it is text.
    pub fn text(&self) -> Option<&str> {
        match self {
            Self::Text(s) => Some(s),
            Self::Num(_) => None,
        }
    }
}

/// The records of a table-like MATLAB value, each a map from field name to scalar: a struct
/// array gives one record per element; a struct element whose fields hold `k` values each
/// (numeric vectors, cells of strings, char matrices) gives `k` records; a cell gives the
/// records of its items in order; an empty array gives none. Fields that are neither a
/// scalar nor text are left out of the record.
pub fn records(value: &MatArray) -> Result<Vec<BTreeMap<String, MatScalar>>, String> {
    let mut out = Vec::new();
    collect_records(value, &mut out, 0)?;
    Ok(out)
}

fn field_values(v: &MatArray) -> Option<Vec<MatScalar>> {
    match v {
        MatArray::Numeric { .. } => Some(v.as_f64s()?.into_iter().map(MatScalar::Num).collect()),
        MatArray::Char { .. } => {
            if let Some(s) = v.as_string() {
                Some(vec![MatScalar::Text(s)])
            } else {
                Some(v.char_rows()?.into_iter().map(|r| MatScalar::Text(r.trim_end().to_string())).collect())
            }
        }
        MatArray::Cell { items, .. } => items
            .iter()
            .map(|i| match i {
                MatArray::Char { .. } => i.as_string().map(MatScalar::Text),
                _ => i.as_scalar().map(MatScalar::Num),
            })
            .collect(),
        _ => None,
    }
}

fn collect_records(value: &MatArray, out: &mut Vec<BTreeMap<String, MatScalar>>, depth: usize) -> Result<(), String> {
    if depth > MAX_DEPTH {
        return Err("records nested too deeply".into());
    }
    if value.numel() == 0 {
        return Ok(());
    }
    match value {
        MatArray::Cell { items, .. } => {
            for i in items {
                collect_records(i, out, depth + 1)?;
            }
            Ok(())
        }
        MatArray::Struct { fields, elements, .. } => {
            for e in elements {
                let cols: Vec<(String, Vec<MatScalar>)> = fields
                    .iter()
                    .zip(e)
                    .filter_map(|(f, v)| field_values(v).filter(|vs| !vs.is_empty()).map(|vs| (f.clone(), vs)))
                    .collect();
                let k = cols.iter().map(|(_, v)| v.len()).max().unwrap_or(0);
                if k > 1 {
                    for (f, v) in &cols {
                        if v.len() != k && v.len() != 1 {
                            return Err(format!(
                                "field {f} holds {} values where the other fields hold {k} (expected one per record)",
                                v.len()
                            ));
                        }
                    }
                }
                for r in 0..k {
                    out.push(
                        cols.iter().map(|(f, v)| (f.clone(), v[if v.len() == 1 { 0 } else { r }].clone())).collect(),
                    );
                }
            }
            Ok(())
        }
        other => Err(format!("expected a struct array or a cell of them, found {}", other.describe())),
    }
}

/// The variables of a MAT-file, in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct MatFile {
    /// The header's descriptive text (`MATLAB 5.0 MAT-file, Platform: ...`).
    pub header_text: String,
    /// `(name, value)` per variable.
    pub variables: Vec<(String, MatArray)>,
}

impl MatFile {
    /// The variable called `name`.
    pub fn get(&self, name: &str) -> Option<&MatArray> {
        self.variables.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }

    /// The variable called `name`, or an error naming the file and the variables it has.
    pub fn require(&self, path: &Path, name: &str) -> Result<&MatArray, DatasetError> {
        self.get(name).ok_or_else(|| {
            let names: Vec<&str> = self.variables.iter().map(|(n, _)| n.as_str()).collect();
            DatasetError::format(path, None, format!("no variable `{name}` (variables: {})", names.join(", ")))
        })
    }
}

/// Read a MAT-file (v5; v7.3 and big-endian files give a clear error).
pub fn read(path: &Path) -> Result<MatFile, DatasetError> {
    countertop_core::deps::note(path);
    let bytes = std::fs::read(path).map_err(|e| DatasetError::Io { path: path.to_owned(), message: e.to_string() })?;
    parse(path, &bytes)
}

/// Parse the bytes of a MAT-file; `path` is used in error messages.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<MatFile, DatasetError> {
    parse_with_limit(path, bytes, max_file_inflated(path)?)
}

/// [`parse`] with an explicit cap on the bytes all compressed variables may inflate to.
pub fn parse_with_limit(path: &Path, bytes: &[u8], max_file_inflated: u64) -> Result<MatFile, DatasetError> {
    let err = |m: String| DatasetError::format(path, None, m);
    if bytes.starts_with(&HDF5_SIGNATURE) || bytes.get(512..520) == Some(&HDF5_SIGNATURE[..]) {
        return Err(err(v73_message()));
    }
    if bytes.starts_with(b"MATLAB 7.3") {
        return Err(err(v73_message()));
    }
    if bytes.len() < 128 {
        return Err(err(format!("{} bytes: shorter than the 128-byte MAT-file header", bytes.len())));
    }
    let header_text = String::from_utf8_lossy(&bytes[..116]).trim_end_matches([' ', '\0']).to_string();
    match &bytes[126..128] {
        b"IM" => {}
        b"MI" => {
            return Err(err(
                "a big-endian MAT-file (endian indicator `MI`): not supported; re-save it on a little-endian machine"
                    .into(),
            ));
        }
        other => {
            return Err(err(format!(
                "no MAT-file v5 endian indicator at byte 126 (found {other:?}, expected \"IM\"): a MATLAB v4 file or not a MAT-file"
            )));
        }
    }
    let version = u16::from_le_bytes([bytes[124], bytes[125]]);
    if version == 0x0200 {
        return Err(err(v73_message()));
    }
    if version != 0x0100 {
        return Err(err(format!("header version 0x{version:04x}, expected 0x0100 (MAT-file v5)")));
    }
    let mut cur = Cursor { bytes, pos: 128 };
    let mut variables = Vec::new();
    let mut inflated_total = 0u64;
    while cur.pos < bytes.len() {
        let at = cur.pos;
        let wrap = |m: String| err(format!("variable {} at byte {at}: {m}", variables.len() + 1));
        let (ty, data) = cur.element().map_err(wrap)?;
        let (name, value) = match ty {
            MI_MATRIX => matrix(data, 0).map_err(wrap)?,
            MI_COMPRESSED => {
                let left = max_file_inflated.saturating_sub(inflated_total);
                let inflated = inflate(data, MAX_INFLATED.min(left)).map_err(|m| {
                    if left < MAX_INFLATED && m.contains("inflates to more than") {
                        wrap(format!(
                            "the file's compressed variables inflate to more than {max_file_inflated} bytes in all \
                             (the per-file cap; set {MAX_FILE_INFLATED_ENV} to allow more)"
                        ))
                    } else {
                        wrap(m)
                    }
                })?;
                inflated_total += inflated.len() as u64;
                let mut inner = Cursor { bytes: &inflated, pos: 0 };
                let (ty, data) = inner.element().map_err(|m| wrap(format!("in the inflated data: {m}")))?;
                if ty != MI_MATRIX {
                    return Err(wrap(format!("inflated data holds element type {ty}, expected 14 (miMATRIX)")));
                }
                matrix(data, 0).map_err(|m| wrap(format!("in the inflated data: {m}")))?
            }
            other => return Err(wrap(format!("element type {other} at top level, expected 14 or 15 (a variable)"))),
        };
        variables.push((name, value));
    }
    Ok(MatFile { header_text, variables })
}

fn v73_message() -> String {
    "a MAT-file v7.3 (HDF5): not readable here; convert it to v7, e.g. in MATLAB `load(f); save(f, '-v7')`, \
     or in Python read it with h5py and write it with scipy.io.savemat"
        .into()
}

fn inflate(data: &[u8], max: u64) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    flate2::read::ZlibDecoder::new(data)
        .take(max + 1)
        .read_to_end(&mut out)
        .map_err(|e| format!("compressed variable does not inflate: {e}"))?;
    if out.len() as u64 > max {
        return Err(format!("compressed variable inflates to more than {max} bytes"));
    }
    Ok(out)
}

struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
}

fn u32_at(b: &[u8], at: usize) -> Result<u32, String> {
    b.get(at..at + 4)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
        .ok_or_else(|| format!("truncated at byte {at} (needed 4 bytes)"))
}

impl<'a> Cursor<'a> {
    fn left(&self) -> usize {
        self.bytes.len() - self.pos
    }

    /// One data element: its type and its data (the cursor moves past it and its padding).
    fn element(&mut self) -> Result<(u32, &'a [u8]), String> {
        let at = self.pos;
        if self.left() < 8 {
            return Err(format!("truncated tag at offset {at}: {} bytes left, a tag takes 8", self.left()));
        }
        let w0 = u32_at(self.bytes, at)?;
        if w0 >> 16 != 0 {
            // Small data element: type and size packed in 4 bytes, data in the next 4.
            let (ty, n) = (w0 & 0xffff, (w0 >> 16) as usize);
            if n > 4 {
                return Err(format!("small element at offset {at} claims {n} bytes (at most 4)"));
            }
            self.pos += 8;
            return Ok((ty, &self.bytes[at + 4..at + 4 + n]));
        }
        let n = u32_at(self.bytes, at + 4)? as usize;
        let start = at + 8;
        if n > self.bytes.len() - start {
            return Err(format!(
                "element at offset {at} (type {w0}) claims {n} bytes, only {} left",
                self.bytes.len() - start
            ));
        }
        let data = &self.bytes[start..start + n];
        let mut end = start + n;
        if w0 != MI_COMPRESSED {
            end = end.div_ceil(8) * 8;
        }
        self.pos = end.min(self.bytes.len());
        Ok((w0, data))
    }

    fn expect(&mut self, what: &str, types: &[u32]) -> Result<(u32, &'a [u8]), String> {
        let at = self.pos;
        let (ty, data) = self.element().map_err(|e| format!("{what}: {e}"))?;
        if !types.contains(&ty) {
            return Err(format!("{what} at offset {at}: element type {ty}, expected one of {types:?}"));
        }
        Ok((ty, data))
    }
}

fn class_name(class: u32) -> Option<&'static str> {
    Some(match class {
        1 => "cell",
        2 => "struct",
        3 => "object",
        4 => "char",
        5 => "sparse",
        6 => "double",
        7 => "single",
        8 => "int8",
        9 => "uint8",
        10 => "int16",
        11 => "uint16",
        12 => "int32",
        13 => "uint32",
        14 => "int64",
        15 => "uint64",
        16 => "function_handle",
        17 => "opaque",
        _ => return None,
    })
}

/// Parse the data of an miMATRIX element: `(name, value)`.
fn matrix(data: &[u8], depth: usize) -> Result<(String, MatArray), String> {
    if depth > MAX_DEPTH {
        return Err(format!("cells and structs nested more than {MAX_DEPTH} deep"));
    }
    if data.is_empty() {
        // MATLAB writes `[]` in a cell or an unset struct field as an empty miMATRIX.
        return Ok((
            String::new(),
            MatArray::Numeric { dims: vec![0, 0], real: MatNumbers::F64(vec![]), imag: None, logical: false },
        ));
    }
    let mut c = Cursor { bytes: data, pos: 0 };
    let (_, flags) = c.expect("array flags", &[MI_UINT32])?;
    let f0 = u32_at(flags, 0).map_err(|e| format!("array flags: {e}"))?;
    let class = f0 & 0xff;
    let (complex, logical) = (f0 & 0x0800 != 0, f0 & 0x0200 != 0);
    let cname = class_name(class).ok_or_else(|| format!("unknown array class {class}"))?;
    let (_, d) = c.expect("dimensions", &[MI_INT32])?;
    if d.len() % 4 != 0 || d.len() < 8 {
        return Err(format!("dimensions: {} bytes, expected at least two int32", d.len()));
    }
    let mut dims = Vec::new();
    for k in 0..d.len() / 4 {
        let v = u32_at(d, 4 * k)? as i32;
        dims.push(usize::try_from(v).map_err(|_| format!("negative dimension {v}"))?);
    }
    let numel = dims
        .iter()
        .try_fold(1usize, |a, &b| a.checked_mul(b))
        .ok_or_else(|| format!("dimensions {dims:?} overflow"))?;
    let (_, n) = c.expect("array name", &[MI_INT8, MI_UINT8])?;
    let name = String::from_utf8_lossy(n).trim_end_matches('\0').to_string();
    let ctx = |m: String| if name.is_empty() { m } else { format!("`{name}`: {m}") };
    let value = match class {
        1 => {
            let mut items = Vec::new();
            for i in 0..numel {
                let (_, d) = c.expect(&format!("cell item {}", i + 1), &[MI_MATRIX]).map_err(ctx)?;
                items.push(matrix(d, depth + 1).map_err(|e| ctx(format!("cell item {}: {e}", i + 1)))?.1);
            }
            MatArray::Cell { dims, items }
        }
        2 => {
            let (_, l) = c.expect("field name length", &[MI_INT32]).map_err(ctx)?;
            let len = u32_at(l, 0).map_err(|e| ctx(format!("field name length: {e}")))? as usize;
            let (_, names) = c.expect("field names", &[MI_INT8, MI_UINT8]).map_err(ctx)?;
            if len == 0 || names.len() % len != 0 {
                return Err(ctx(format!(
                    "field names take {} bytes, not a multiple of the name length {len}",
                    names.len()
                )));
            }
            let fields: Vec<String> = names
                .chunks(len)
                .map(|ch| String::from_utf8_lossy(ch.split(|b| *b == 0).next().unwrap_or(&[])).into_owned())
                .collect();
            if fields.is_empty() && numel > 1 << 20 {
                return Err(ctx(format!("a struct without fields claims {numel} elements")));
            }
            let mut elements = Vec::new();
            for i in 0..numel {
                let mut e = Vec::new();
                for f in &fields {
                    let what = format!("element {} field {f}", i + 1);
                    let (_, d) = c.expect(&what, &[MI_MATRIX]).map_err(ctx)?;
                    e.push(matrix(d, depth + 1).map_err(|m| ctx(format!("{what}: {m}")))?.1);
                }
                elements.push(e);
            }
            MatArray::Struct { dims, fields, elements }
        }
        4 => {
            let chars = if numel == 0 && c.left() == 0 {
                Vec::new()
            } else {
                let (ty, d) = c.element().map_err(|e| ctx(format!("char data: {e}")))?;
                decode_chars(ty, d).map_err(ctx)?
            };
            let vector = dims.iter().filter(|d| **d > 1).count() <= 1;
            if chars.len() != numel && !vector {
                return Err(ctx(format!("{} characters for a {dims:?} char array", chars.len())));
            }
            MatArray::Char { dims, chars }
        }
        6..=15 => {
            let (ty, d) = c.element().map_err(|e| ctx(format!("real part: {e}")))?;
            let real = numbers(class, ty, d).map_err(|e| ctx(format!("real part: {e}")))?;
            if real.len() != numel {
                return Err(ctx(format!("{} values for dimensions {dims:?} ({numel} elements)", real.len())));
            }
            let imag = if complex {
                let (ty, d) = c.element().map_err(|e| ctx(format!("imaginary part: {e}")))?;
                let im = numbers(class, ty, d).map_err(|e| ctx(format!("imaginary part: {e}")))?;
                if im.len() != numel {
                    return Err(ctx(format!("{} imaginary values for {numel} elements", im.len())));
                }
                Some(im)
            } else {
                None
            };
            MatArray::Numeric { dims, real, imag, logical }
        }
        _ => MatArray::Unsupported { class: cname, dims },
    };
    Ok((name, value))
}

fn decode_chars(ty: u32, d: &[u8]) -> Result<Vec<char>, String> {
    match ty {
        MI_UTF8 => Ok(std::str::from_utf8(d).map_err(|e| format!("char data is not UTF-8: {e}"))?.chars().collect()),
        MI_INT8 | MI_UINT8 => Ok(d.iter().map(|b| char::from(*b)).collect()),
        MI_UINT16 | MI_UTF16 | MI_INT16 => {
            if !d.len().is_multiple_of(2) {
                return Err(format!("UTF-16 char data of {} bytes (odd)", d.len()));
            }
            let units = d.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]]));
            Ok(char::decode_utf16(units).map(|r| r.unwrap_or(char::REPLACEMENT_CHARACTER)).collect())
        }
        MI_UTF32 | MI_UINT32 | MI_INT32 => {
            if !d.len().is_multiple_of(4) {
                return Err(format!("UTF-32 char data of {} bytes (not a multiple of 4)", d.len()));
            }
            Ok(d.chunks_exact(4)
                .map(|c| {
                    char::from_u32(u32::from_le_bytes([c[0], c[1], c[2], c[3]])).unwrap_or(char::REPLACEMENT_CHARACTER)
                })
                .collect())
        }
        other => Err(format!("char data of element type {other}, expected UTF-8, UTF-16, UTF-32 or 8-bit")),
    }
}

/// A stored value: integers kept exact, floats as `f64`.
#[derive(Clone, Copy)]
enum Raw {
    Int(i128),
    Float(f64),
}

fn raw_values(ty: u32, d: &[u8]) -> Result<Vec<Raw>, String> {
    let size = match ty {
        MI_INT8 | MI_UINT8 => 1,
        MI_INT16 | MI_UINT16 => 2,
        MI_INT32 | MI_UINT32 | MI_SINGLE => 4,
        MI_DOUBLE | MI_INT64 | MI_UINT64 => 8,
        other => return Err(format!("element type {other} is not numeric")),
    };
    if !d.len().is_multiple_of(size) {
        return Err(format!("{} bytes of type {ty}, not a multiple of {size}", d.len()));
    }
    Ok(d.chunks_exact(size)
        .map(|c| {
            let mut b = [0u8; 8];
            b[..size].copy_from_slice(c);
            match ty {
                MI_INT8 => Raw::Int(c[0] as i8 as i128),
                MI_UINT8 => Raw::Int(c[0] as i128),
                MI_INT16 => Raw::Int(i16::from_le_bytes([c[0], c[1]]) as i128),
                MI_UINT16 => Raw::Int(u16::from_le_bytes([c[0], c[1]]) as i128),
                MI_INT32 => Raw::Int(i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i128),
                MI_UINT32 => Raw::Int(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i128),
                MI_SINGLE => Raw::Float(f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64),
                MI_INT64 => Raw::Int(i64::from_le_bytes(b) as i128),
                MI_UINT64 => Raw::Int(u64::from_le_bytes(b) as i128),
                _ => Raw::Float(f64::from_le_bytes(b)),
            }
        })
        .collect())
}

/// The stored values converted to the array's class (MATLAB may store a double array as
/// small integers to save space).
fn numbers(class: u32, ty: u32, d: &[u8]) -> Result<MatNumbers, String> {
    // The common cases, stored as their class: no intermediate copy.
    if class == 6 && ty == MI_DOUBLE && d.len().is_multiple_of(8) {
        return Ok(MatNumbers::F64(
            d.chunks_exact(8).map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])).collect(),
        ));
    }
    if class == 7 && ty == MI_SINGLE && d.len().is_multiple_of(4) {
        return Ok(MatNumbers::F32(d.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()));
    }
    let raw = raw_values(ty, d)?;
    macro_rules! ints {
        ($variant:ident, $t:ty) => {
            MatNumbers::$variant(
                raw.iter()
                    .map(|r| match *r {
                        Raw::Int(i) => {
                            <$t>::try_from(i).map_err(|_| format!("{i} out of range for {}", stringify!($t)))
                        }
                        Raw::Float(f) if f.fract() == 0.0 && f >= <$t>::MIN as f64 && f <= <$t>::MAX as f64 => {
                            Ok(f as $t)
                        }
                        Raw::Float(f) => Err(format!("{f} is not a {}", stringify!($t))),
                    })
                    .collect::<Result<_, _>>()?,
            )
        };
    }
    let as_f64 = |r: &Raw| match *r {
        Raw::Int(i) => i as f64,
        Raw::Float(f) => f,
    };
    Ok(match class {
        6 => MatNumbers::F64(raw.iter().map(as_f64).collect()),
        7 => MatNumbers::F32(raw.iter().map(|r| as_f64(r) as f32).collect()),
        8 => ints!(I8, i8),
        9 => ints!(U8, u8),
        10 => ints!(I16, i16),
        11 => ints!(U16, u16),
        12 => ints!(I32, i32),
        13 => ints!(U32, u32),
        14 => ints!(I64, i64),
        _ => ints!(U64, u64),
    })
}
