//! File helpers: atomic writes and numeric CSV tables with line-numbered errors.

use std::fs;
use std::io::Write;
use std::path::Path;

use crate::{Error, Result};

/// Parses TOML text into `T` (unknown keys are errors where `T` denies them): a syntax or type
/// error names `source_name`, the 1-based line, and quotes that line.
pub fn parse_toml<T: serde::de::DeserializeOwned>(text: &str, source_name: &str) -> Result<T> {
    toml::from_str(text).map_err(|e| {
        let line = e.span().map_or(1, |s| {
            text[..s.start.min(text.len())].matches('\n').count() + 1
        });
        let quoted = text
            .lines()
            .nth(line - 1)
            .map(str::trim)
            .unwrap_or_default();
        Error::Parse {
            source_name: source_name.to_string(),
            line,
            reason: format!("`{quoted}`: {}", e.message()),
        }
    })
}

/// Parses TOML text into a config `T` and validates it: a syntax or type error as
/// [`parse_toml`], an out-of-range value as [`Error::InvalidConfig`] naming `source_name` too.
pub fn parse_config<T: serde::de::DeserializeOwned>(
    text: &str,
    source_name: &str,
    validate: impl FnOnce(&T) -> Result<()>,
) -> Result<T> {
    let cfg: T = parse_toml(text, source_name)?;
    validate(&cfg).map_err(|e| match e {
        Error::InvalidConfig { field, reason } => Error::InvalidConfig {
            field,
            reason: format!("{reason} (in {source_name})"),
        },
        other => other,
    })?;
    Ok(cfg)
}

/// Writes `bytes` to `path` atomically: into a sibling temporary file, fsync, rename, fsync the
/// directory. A crash or error leaves either the old file or the new one, never a half-written one.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| Error::io(path, std::io::Error::other("path has no file name")))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)?;
        // Make the rename itself durable; not every platform can open a directory.
        if let Ok(d) = fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    result.map_err(|e| {
        let _ = fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// A table of finite numbers read from CSV.
#[derive(Clone, Debug, PartialEq)]
pub struct NumericTable {
    /// Column names, when the file has a header row.
    pub header: Option<Vec<String>>,
    /// Rows, each with exactly `header.len()` (or the first row's) columns.
    pub rows: Vec<Vec<f64>>,
    /// 1-based line number of each row in the file, for error messages downstream.
    pub lines: Vec<usize>,
}

/// How a header row is treated by [`read_numeric_csv`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Header {
    /// The first row must be a header.
    Required,
    /// The first row is a header if any of its fields is not a number.
    Optional,
}

/// Reads a CSV file of finite numbers. Blank lines are skipped; every row must have the same
/// number of columns; NaN, infinities and non-numbers are errors naming the line and column.
pub fn read_numeric_csv(path: &Path, header: Header) -> Result<NumericTable> {
    let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_numeric_csv(&text, &path.display().to_string(), header)
}

/// [`read_numeric_csv`] on text already in memory; `source_name` labels errors.
pub fn parse_numeric_csv(text: &str, source_name: &str, header: Header) -> Result<NumericTable> {
    let parse_err = |line: usize, reason: String| Error::Parse {
        source_name: source_name.to_string(),
        line,
        reason,
    };
    let mut table = NumericTable {
        header: None,
        rows: Vec::new(),
        lines: Vec::new(),
    };
    let mut width = None;
    // Hand-split rather than the `csv` crate: numeric tables need no quoting, and csv's record
    // positions skip blank lines, which would put wrong line numbers in users' error messages.
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        if raw.trim().is_empty() {
            continue;
        }
        let record: Vec<&str> = raw.split(',').map(str::trim).collect();
        let first = width.is_none() && table.header.is_none();
        if first {
            let is_header = match header {
                Header::Required => true,
                Header::Optional => record.iter().any(|f| f.parse::<f64>().is_err()),
            };
            if is_header {
                let names: Vec<String> = record.iter().map(|f| f.to_string()).collect();
                if let Some(i) = names.iter().position(String::is_empty) {
                    return Err(parse_err(line, format!("header column {} is empty", i + 1)));
                }
                width = Some(names.len());
                table.header = Some(names);
                continue;
            }
        }
        let expected = *width.get_or_insert(record.len());
        if record.len() != expected {
            return Err(parse_err(
                line,
                format!("expected {expected} columns, found {}", record.len()),
            ));
        }
        let mut row = Vec::with_capacity(expected);
        for (col, field) in record.iter().enumerate() {
            let v: f64 = field.parse().map_err(|_| {
                parse_err(
                    line,
                    format!("column {}: `{field}` is not a number", col + 1),
                )
            })?;
            if !v.is_finite() {
                return Err(parse_err(
                    line,
                    format!("column {}: `{field}` is not finite", col + 1),
                ));
            }
            row.push(v);
        }
        table.rows.push(row);
        table.lines.push(line);
    }
    Ok(table)
}

/// Deserialises `null` (how serde_json writes NaN and infinities) back as NaN, for f64 fields
/// of the JSON records (`#[serde(deserialize_with = "crate::io::f64_or_nan")]`).
pub(crate) fn f64_or_nan<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> std::result::Result<f64, D::Error> {
    use serde::Deserialize as _;
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn optional_header_is_detected() -> Result<()> {
        let t = parse_numeric_csv("u1,u2\n1,2\n\n3,4\n", "t", Header::Optional)?;
        assert_eq!(t.header, Some(vec!["u1".to_string(), "u2".to_string()]));
        assert_eq!(t.rows, vec![vec![1.0, 2.0], vec![3.0, 4.0]]);
        assert_eq!(t.lines, vec![2, 4]);
        let t = parse_numeric_csv("1,2\n3,4\n", "t", Header::Optional)?;
        assert_eq!(t.header, None);
        assert_eq!(t.rows.len(), 2);
        Ok(())
    }

    #[test]
    fn bad_rows_name_their_line() {
        for (text, line, needle) in [
            ("a,b\n1,2\n3\n", 3, "expected 2 columns"),
            ("a,b\n1,2\n3,x\n", 3, "`x` is not a number"),
            ("1,2\nNaN,1\n", 2, "not finite"),
            ("1,2\n1,inf\n", 2, "not finite"),
        ] {
            match parse_numeric_csv(text, "f.csv", Header::Optional) {
                Err(Error::Parse {
                    line: l, reason, ..
                }) => {
                    assert_eq!(l, line, "{text:?}");
                    assert!(reason.contains(needle), "{reason}");
                }
                other => panic!("{text:?}: expected a parse error, got {other:?}"),
            }
        }
    }

    #[test]
    fn atomic_write_replaces_whole_file() -> Result<()> {
        let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
        let path = dir.path().join("a.txt");
        atomic_write(&path, b"first")?;
        atomic_write(&path, b"second")?;
        assert_eq!(fs::read(&path).map_err(|e| Error::io(&path, e))?, b"second");
        let leftovers = fs::read_dir(dir.path())
            .map_err(|e| Error::io(dir.path(), e))?
            .count();
        assert_eq!(leftovers, 1, "no temporary file is left behind");
        Ok(())
    }
}
