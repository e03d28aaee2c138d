//! A small PBM (portable bitmap) reader for BigBird's masks, `P4` (binary) and `P1` (ASCII).
//! Written here rather than taken from `image` because `image` has no PBM decoder in the
//! features the workspace enables, and BigBird's masks need only this much. Black (bit 1) is
//! the object.

use crate::DetectError;
use std::path::Path;

/// A binary mask: `true` where the object is.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Mask {
    pub width: u32,
    pub height: u32,
    pub bits: Vec<bool>,
}

impl Mask {
    pub fn get(&self, i: u32, j: u32) -> bool {
        self.bits[j as usize * self.width as usize + i as usize]
    }
}

pub(crate) fn read_pbm(path: &Path) -> Result<Mask, DetectError> {
    let bytes = std::fs::read(path).map_err(|source| DetectError::Io { path: path.to_owned(), source })?;
    parse_pbm(&bytes).map_err(|message| DetectError::Format { path: path.to_owned(), message })
}

fn parse_pbm(bytes: &[u8]) -> Result<Mask, String> {
    let mut pos = 0usize;
    // Skip whitespace and `#` comments, then read one token.
    let token = |pos: &mut usize| -> Option<String> {
        loop {
            while *pos < bytes.len() && bytes[*pos].is_ascii_whitespace() {
                *pos += 1;
            }
            if *pos < bytes.len() && bytes[*pos] == b'#' {
                while *pos < bytes.len() && bytes[*pos] != b'\n' {
                    *pos += 1;
                }
            } else {
                break;
            }
        }
        let start = *pos;
        while *pos < bytes.len() && !bytes[*pos].is_ascii_whitespace() && bytes[*pos] != b'#' {
            *pos += 1;
        }
        (*pos > start).then(|| String::from_utf8_lossy(&bytes[start..*pos]).into_owned())
    };
    let magic = token(&mut pos).ok_or("empty file, expected a PBM header (P1 or P4)")?;
    if magic != "P4" && magic != "P1" {
        return Err(format!("magic number {magic:?}, expected \"P4\" or \"P1\" (a PBM bitmap)"));
    }
    let mut dim = |what: &str| -> Result<u32, String> {
        let t = token(&mut pos).ok_or_else(|| format!("header ends before the {what}"))?;
        t.parse::<u32>().ok().filter(|v| *v > 0).ok_or_else(|| format!("{what} {t:?}, expected a positive integer"))
    };
    let width = dim("width")?;
    let height = dim("height")?;
    let n = width as usize * height as usize;
    if magic == "P4" {
        pos += 1; // the single whitespace after the height
        let row_bytes = width.div_ceil(8) as usize;
        let need = row_bytes * height as usize;
        let data = bytes.get(pos..).unwrap_or(&[]);
        // Check the data is there before allocating anything sized by the header.
        if data.len() < need {
            return Err(format!("{width}x{height} needs {need} bytes of pixel data, found {}", data.len()));
        }
        let mut bits = Vec::with_capacity(n);
        for j in 0..height as usize {
            let row = &data[j * row_bytes..(j + 1) * row_bytes];
            bits.extend((0..width as usize).map(|i| row[i / 8] & (0x80 >> (i % 8)) != 0));
        }
        Ok(Mask { width, height, bits })
    } else {
        let data = bytes.get(pos..).unwrap_or(&[]);
        let mut bits = Vec::new();
        for &b in data {
            match b {
                b'0' => bits.push(false),
                b'1' => bits.push(true),
                c if c.is_ascii_whitespace() => {}
                c => return Err(format!("pixel character {:?}, expected 0 or 1", c as char)),
            }
            if bits.len() == n {
                break;
            }
        }
        if bits.len() < n {
            return Err(format!("{width}x{height} needs {n} pixels, found {}", bits.len()));
        }
        Ok(Mask { width, height, bits })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn reads_binary_and_ascii_and_refuses_short_data() {
        // 10x2, P4: row 0 = 1000 0000 | 01.. ; row 1 = 0000 0001 | 10..
        let mut p4 = b"P4\n# a comment\n10 2\n".to_vec();
        p4.extend_from_slice(&[0b1000_0000, 0b0100_0000, 0b0000_0001, 0b1000_0000]);
        let m = parse_pbm(&p4).unwrap();
        assert_eq!((m.width, m.height), (10, 2));
        let on: Vec<(u32, u32)> =
            (0..2).flat_map(|j| (0..10).map(move |i| (i, j))).filter(|&(i, j)| m.get(i, j)).collect();
        assert_eq!(on, vec![(0, 0), (9, 0), (7, 1), (8, 1)]);
        let p1 = parse_pbm(b"P1\n3 2\n1 0 0\n0 0 1\n").unwrap();
        assert_eq!(p1.bits, vec![true, false, false, false, false, true]);
        assert!(parse_pbm(b"P4\n10 2\n\x00").unwrap_err().contains("needs 4 bytes"));
        assert!(parse_pbm(b"P4\n100000 100000\n").unwrap_err().contains("needs"));
        assert!(parse_pbm(b"P5\n1 1\n\x00").unwrap_err().contains("magic"));
        assert!(parse_pbm(b"P1\n0 2\n").unwrap_err().contains("width"));
    }
}
