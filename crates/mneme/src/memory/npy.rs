//! Minimal `.npy` (format 1.0) reading and writing of 2-D little-endian f64 arrays, so a block's
//! transitions open directly with `numpy.load`. Hand-written: the format is a 10-byte preamble
//! and a Python-dict header (numpy's NEP 1), about forty lines, which does not justify a
//! dependency.

use std::path::Path;

use crate::{Error, Result};

const MAGIC: &[u8] = b"\x93NUMPY\x01\x00";

/// Serialises a row-major `rows x cols` f64 matrix as `.npy` bytes.
pub fn to_npy(data: &[f64], rows: usize, cols: usize) -> Vec<u8> {
    let mut header =
        format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    // Pad with spaces so that the data starts at a multiple of 64 bytes; end with a newline.
    let unpadded = MAGIC.len() + 2 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(MAGIC.len() + 2 + header.len() + data.len() * 8);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Parses `.npy` bytes written by [`to_npy`] (or numpy for a C-order `<f8` 2-D array):
/// returns (data, rows, cols). `path` names the file in errors.
pub fn from_npy(bytes: &[u8], path: &Path) -> Result<(Vec<f64>, usize, usize)> {
    let corrupt = |reason: String| Error::Corrupt {
        path: path.to_path_buf(),
        reason,
    };
    if bytes.len() < MAGIC.len() + 2 || &bytes[..MAGIC.len()] != MAGIC {
        return Err(corrupt("not a version 1.0 .npy file".into()));
    }
    let len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let start = 10 + len;
    let header = bytes
        .get(10..start)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| corrupt("truncated or non-text header".into()))?;
    if !header.contains("'descr': '<f8'") || !header.contains("'fortran_order': False") {
        return Err(corrupt(format!(
            "expected a C-order little-endian f64 array, header: {}",
            header.trim()
        )));
    }
    let shape = header
        .split("'shape': (")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| corrupt("header has no shape".into()))?;
    let dims: Vec<usize> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse()
                .map_err(|_| corrupt(format!("bad shape `{shape}`")))
        })
        .collect::<Result<_>>()?;
    let [rows, cols] = dims[..] else {
        return Err(corrupt(format!("expected a 2-D array, shape ({shape})")));
    };
    let body = &bytes[start..];
    if body.len() != rows * cols * 8 {
        return Err(corrupt(format!(
            "{} data bytes, shape ({rows}, {cols}) needs {}",
            body.len(),
            rows * cols * 8
        )));
    }
    let data = body
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
        .collect();
    Ok((data, rows, cols))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_aligned_header() -> Result<()> {
        let data = [1.0, -2.5, 3.25, f64::MIN_POSITIVE, 1e300, 0.0];
        let bytes = to_npy(&data, 2, 3);
        let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!(
            (10 + header_len) % 64,
            0,
            "data is 64-byte aligned as numpy expects"
        );
        assert_eq!(bytes[10 + header_len - 1], b'\n');
        let (back, r, c) = from_npy(&bytes, Path::new("x.npy"))?;
        assert_eq!((r, c), (2, 3));
        assert_eq!(back, data);
        Ok(())
    }

    #[test]
    fn truncated_and_foreign_files_are_refused() {
        let bytes = to_npy(&[1.0, 2.0], 1, 2);
        assert!(from_npy(&bytes[..bytes.len() - 1], Path::new("a.npy")).is_err());
        assert!(from_npy(b"PK\x03\x04 not npy", Path::new("a.npy")).is_err());
        let f32_header = String::from_utf8_lossy(&bytes).replace("<f8", "<f4");
        assert!(from_npy(f32_header.as_bytes(), Path::new("a.npy")).is_err());
    }
}
