//! The CSV files a lab records (flange poses, shaft lines): header-addressed columns, `#`
//! comments, and errors that name the file, the line and the column.
//!
//! Deliberately tiny instead of a CSV crate: the files are numeric, comma-separated, without
//! quoting, and the one thing that matters is an error message a technician can act on
//! ("poses.csv line 14, column `qz`: `0.7o7` is not a number").

use std::path::Path;

/// Why a table could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    #[error("{path}: cannot read: {error}")]
    Io { path: String, error: std::io::Error },
    #[error("{path}: no header line (expected columns {expected})")]
    NoHeader { path: String, expected: String },
    #[error("{path} line {line}: header lacks column `{column}` (found: {found}; expected {expected})")]
    MissingColumn {
        path: String,
        line: usize,
        column: String,
        found: String,
        expected: String,
    },
    #[error("{path} line {line}: {found} fields, the header has {expected}")]
    FieldCount {
        path: String,
        line: usize,
        found: usize,
        expected: usize,
    },
    #[error("{path} line {line}, column `{column}`: `{value}` is not a finite number")]
    NotANumber {
        path: String,
        line: usize,
        column: String,
        value: String,
    },
    #[error("{path} line {line}: {reason}")]
    Row { path: String, line: usize, reason: String },
}

/// A parsed table: header names and the data rows with their 1-based line numbers.
#[derive(Debug, Clone)]
pub struct Table {
    pub origin: String,
    pub header: Vec<String>,
    pub header_line: usize,
    pub rows: Vec<(usize, Vec<String>)>,
}

impl Table {
    pub fn load(path: &Path) -> Result<Self, TableError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| TableError::Io {
            path: origin.clone(),
            error,
        })?;
        Self::parse(&text, &origin)
    }

    /// Splits `text` into header and rows; blank lines and `#` comments are skipped.
    pub fn parse(text: &str, origin: &str) -> Result<Self, TableError> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim()))
            .filter(|(_, l)| !l.is_empty());
        let Some((header_line, header)) = lines.next() else {
            return Err(TableError::NoHeader {
                path: origin.into(),
                expected: String::new(),
            });
        };
        let header: Vec<String> = header.split(',').map(|s| s.trim().to_ascii_lowercase()).collect();
        let mut rows = Vec::new();
        for (line, l) in lines {
            let fields: Vec<String> = l.split(',').map(|s| s.trim().to_string()).collect();
            if fields.len() != header.len() {
                return Err(TableError::FieldCount {
                    path: origin.into(),
                    line,
                    found: fields.len(),
                    expected: header.len(),
                });
            }
            rows.push((line, fields));
        }
        Ok(Table {
            origin: origin.into(),
            header,
            header_line,
            rows,
        })
    }

    pub fn has(&self, column: &str) -> bool {
        self.header.iter().any(|h| h == column)
    }

    /// Index of `column`; the error lists what the header has and `expected`.
    pub fn column(&self, column: &str, expected: &str) -> Result<usize, TableError> {
        self.header
            .iter()
            .position(|h| h == column)
            .ok_or_else(|| TableError::MissingColumn {
                path: self.origin.clone(),
                line: self.header_line,
                column: column.into(),
                found: self.header.join(","),
                expected: expected.into(),
            })
    }

    /// The finite number in `row` at column index `col`.
    pub fn number(&self, row: &(usize, Vec<String>), col: usize) -> Result<f64, TableError> {
        let value = &row.1[col];
        value
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| TableError::NotANumber {
                path: self.origin.clone(),
                line: row.0,
                column: self.header[col].clone(),
                value: value.clone(),
            })
    }

    /// A row-level error (a value that parses but makes no sense).
    pub fn row_error(&self, line: usize, reason: impl Into<String>) -> TableError {
        TableError::Row {
            path: self.origin.clone(),
            line,
            reason: reason.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_name_the_line_and_the_column() {
        let t = Table::parse("# comment\nx_m, y_m\n1, 2\n\n3, 4o\n", "f.csv").unwrap();
        assert_eq!(t.rows.len(), 2);
        let y = t.column("y_m", "x_m,y_m").unwrap();
        assert_eq!(t.number(&t.rows[0], y).unwrap(), 2.0);
        let e = t.number(&t.rows[1], y).unwrap_err().to_string();
        assert!(e.contains("f.csv line 5, column `y_m`") && e.contains("4o"), "{e}");
        let e = t.column("z_m", "x_m,y_m,z_m").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("`z_m`"), "{e}");
        let e = Table::parse("a,b\n1,2,3\n", "g.csv").unwrap_err().to_string();
        assert!(e.contains("g.csv line 2") && e.contains("3 fields"), "{e}");
        assert!(Table::parse("\n# only comments\n", "h.csv").is_err());
    }
}
