//! PLY point clouds with `x y z` and optional colour (`red green blue` or
//! `diffuse_red diffuse_green diffuse_blue`), ASCII or binary little-endian. Only the vertex
//! element is read; other elements after it are ignored.

use crate::DatasetError;
use std::path::Path;

/// Points and colours of a PLY file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlyPoints {
    /// Positions.
    pub positions: Vec<[f32; 3]>,
    /// Colours, when the file has them.
    pub colors: Option<Vec<[u8; 3]>>,
}

fn size_of(t: &str) -> Option<usize> {
    Some(match t {
        "char" | "uchar" | "int8" | "uint8" => 1,
        "short" | "ushort" | "int16" | "uint16" => 2,
        "int" | "uint" | "float" | "int32" | "uint32" | "float32" => 4,
        "double" | "float64" => 8,
        _ => return None,
    })
}

fn read_le(t: &str, b: &[u8]) -> f64 {
    match t {
        "char" | "int8" => b[0] as i8 as f64,
        "uchar" | "uint8" => b[0] as f64,
        "short" | "int16" => i16::from_le_bytes([b[0], b[1]]) as f64,
        "ushort" | "uint16" => u16::from_le_bytes([b[0], b[1]]) as f64,
        "int" | "int32" => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        "uint" | "uint32" => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        "float" | "float32" => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        _ => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
    }
}

/// Read a PLY file's vertices.
pub fn read(path: &Path) -> Result<PlyPoints, DatasetError> {
    countertop_core::deps::note(path);
    let data = std::fs::read(path).map_err(|e| DatasetError::Io { path: path.to_owned(), message: e.to_string() })?;
    // The header ends with `end_header` and LF, or CRLF (files written on Windows).
    let lf = data.windows(11).position(|w| w == b"end_header\n");
    let crlf = data.windows(12).position(|w| w == b"end_header\r\n");
    let (end, skip) = match (lf, crlf) {
        (Some(a), Some(b)) if b < a => (b, 12),
        (Some(a), _) => (a, 11),
        (None, Some(b)) => (b, 12),
        (None, None) => {
            let hint = if data.windows(10).any(|w| w == b"end_header") {
                "an `end_header` not followed by a line end"
            } else {
                "no `end_header` line (a PLY header ends with one)"
            };
            return Err(DatasetError::format(path, None, hint));
        }
    };
    let header =
        std::str::from_utf8(&data[..end]).map_err(|_| DatasetError::format(path, None, "header is not text"))?;
    let body = &data[end + skip..];
    let mut lines = header.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err(DatasetError::format(path, Some(1), "not a PLY file (first line is not `ply`)"));
    }
    let (mut format, mut count, mut props, mut in_vertex, mut seen_vertex) =
        (String::new(), 0usize, Vec::new(), false, false);
    // Elements after the vertices (a mesh's faces) follow their data; one before them would
    // make the vertex data start somewhere this reader does not compute.
    let mut elements_after = false;
    for (n, l) in lines.enumerate() {
        let f: Vec<&str> = l.split_whitespace().collect();
        match f.as_slice() {
            ["format", fmt, _] => format = (*fmt).to_string(),
            ["element", "vertex", c] => {
                count = c.parse().map_err(|_| {
                    DatasetError::format(path, Some(n + 2), format!("vertex count {c:?} is not a number"))
                })?;
                in_vertex = true;
                seen_vertex = true;
            }
            ["element", name, ..] => {
                if !seen_vertex {
                    return Err(DatasetError::format(
                        path,
                        Some(n + 2),
                        format!("element {name:?} comes before `element vertex`: not supported (vertices first)"),
                    ));
                }
                in_vertex = false;
                elements_after = true;
            }
            ["property", "list", ..] if in_vertex => {
                return Err(DatasetError::format(path, Some(n + 2), "list properties on vertices are not supported"));
            }
            ["property", t, name] if in_vertex => {
                let s = size_of(t)
                    .ok_or_else(|| DatasetError::format(path, Some(n + 2), format!("unknown property type {t:?}")))?;
                props.push(((*name).to_string(), (*t).to_string(), s));
            }
            _ => {}
        }
    }
    if !seen_vertex {
        return Err(DatasetError::format(path, None, "no `element vertex`"));
    }
    let idx = |names: &[&str]| props.iter().position(|(n, _, _)| names.contains(&n.as_str()));
    let (Some(ix), Some(iy), Some(iz)) = (idx(&["x"]), idx(&["y"]), idx(&["z"])) else {
        return Err(DatasetError::format(path, None, "vertices lack x, y or z"));
    };
    let colour = match (idx(&["red", "diffuse_red"]), idx(&["green", "diffuse_green"]), idx(&["blue", "diffuse_blue"]))
    {
        (Some(r), Some(g), Some(b)) => Some([r, g, b]),
        _ => None,
    };
    let stride: usize = props.iter().map(|p| p.2).sum();
    let mut positions = Vec::new();
    let mut colors = colour.map(|_| Vec::new());
    match format.as_str() {
        "binary_little_endian" => {
            // The header's count is checked against the bytes there before anything is sized by it.
            if count.saturating_mul(stride) > body.len() {
                return Err(DatasetError::format(
                    path,
                    None,
                    format!("header claims {count} vertices of {stride} bytes, but only {} bytes follow", body.len()),
                ));
            }
            if !elements_after && body.len() != count * stride {
                return Err(DatasetError::format(
                    path,
                    None,
                    format!(
                        "{} bytes after the {count} vertices of {stride} bytes, and no other element is declared: \
                         the vertex count in the header is too small, or the file has something appended",
                        body.len() - count * stride
                    ),
                ));
            }
            positions.reserve(count);
            let mut offsets = Vec::with_capacity(props.len());
            let mut o = 0;
            for p in &props {
                offsets.push(o);
                o += p.2;
            }
            let val = |rec: &[u8], k: usize| read_le(&props[k].1, &rec[offsets[k]..offsets[k] + props[k].2]);
            for rec in body.chunks_exact(stride).take(count) {
                positions.push([val(rec, ix) as f32, val(rec, iy) as f32, val(rec, iz) as f32]);
                if let (Some(c), Some(cols)) = (colour, colors.as_mut()) {
                    cols.push(c.map(|k| val(rec, k).clamp(0.0, 255.0) as u8));
                }
            }
        }
        "ascii" => {
            let text =
                std::str::from_utf8(body).map_err(|_| DatasetError::format(path, None, "ASCII body is not text"))?;
            let header_lines = header.lines().count() + 1;
            let mut data_lines = text.lines().filter(|l| !l.trim().is_empty());
            for (n, l) in data_lines.by_ref().take(count).enumerate() {
                let v: Vec<f64> =
                    l.split_whitespace().map(|x| x.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| {
                        DatasetError::format(path, Some(header_lines + n + 1), "a vertex value is not a number")
                    })?;
                if v.len() != props.len() {
                    return Err(DatasetError::format(
                        path,
                        Some(header_lines + n + 1),
                        format!("{} values, expected {}", v.len(), props.len()),
                    ));
                }
                positions.push([v[ix] as f32, v[iy] as f32, v[iz] as f32]);
                if let (Some(c), Some(cols)) = (colour, colors.as_mut()) {
                    cols.push(c.map(|k| v[k].clamp(0.0, 255.0) as u8));
                }
            }
            if !elements_after && positions.len() == count && data_lines.next().is_some() {
                return Err(DatasetError::format(
                    path,
                    None,
                    format!(
                        "more data lines than the {count} vertices the header declares, and no other element: \
                         the vertex count in the header is too small"
                    ),
                ));
            }
        }
        other => {
            return Err(DatasetError::format(
                path,
                None,
                format!("format {other:?} is not supported (ascii, binary_little_endian)"),
            ));
        }
    }
    if let Some(i) = positions.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(DatasetError::format(
            path,
            None,
            format!("vertex {i} has a coordinate that is not a finite number"),
        ));
    }
    if positions.len() != count {
        return Err(DatasetError::format(
            path,
            None,
            format!("header claims {count} vertices, the file holds {}", positions.len()),
        ));
    }
    Ok(PlyPoints { positions, colors })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_binary_and_broken_files() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.ply");
        std::fs::write(&p, "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar diffuse_red\nproperty uchar diffuse_green\nproperty uchar diffuse_blue\nend_header\n1 2 3 10 20 30\n4 5 6 1 2 3\n").unwrap();
        let r = read(&p).unwrap();
        assert_eq!(r.positions, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert_eq!(r.colors.unwrap()[0], [10, 20, 30]);
        let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
        for v in [1.5f32, -2.0, 3.25] {
            b.extend(v.to_le_bytes());
        }
        std::fs::write(&p, &b).unwrap();
        assert_eq!(read(&p).unwrap().positions, vec![[1.5, -2.0, 3.25]]);
        let huge = String::from_utf8_lossy(&b).replace("element vertex 1", "element vertex 4000000000");
        let mut hb = huge.as_bytes()[..huge.find("end_header\n").unwrap() + 11].to_vec();
        hb.extend(&b[b.len() - 12..]);
        std::fs::write(&p, &hb).unwrap();
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("4000000000") && e.contains("a.ply"), "{e}");
        std::fs::write(&p, "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n").unwrap();
        assert!(read(&p).unwrap_err().to_string().contains("claims 3"));
        std::fs::write(&p, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n").unwrap();
        assert!(read(&p).unwrap_err().to_string().contains("lack x, y or z"));
        std::fs::write(&p, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 nan 3\n").unwrap();
        assert!(read(&p).unwrap_err().to_string().contains("vertex 0"));
        std::fs::write(&p, "nope").unwrap();
        assert!(read(&p).unwrap_err().to_string().contains("end_header"));
        // Windows line ends: read as the same file.
        std::fs::write(&p, "ply\r\nformat ascii 1.0\r\nelement vertex 2\r\nproperty float x\r\nproperty float y\r\nproperty float z\r\nend_header\r\n1 2 3\r\n4 5 6\r\n").unwrap();
        let crlf = read(&p).unwrap();
        assert_eq!(crlf.positions, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    }
}
