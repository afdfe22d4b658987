//! Reading CSV tables of records: a header row, named columns; a missing
//! column or a cell that is not a number is an error naming the column and row.

use std::path::Path;

use crate::error::{AnalysisError, Result};

/// A CSV file read into memory.
pub struct CsvTable {
    path: String,
    headers: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl CsvTable {
    /// Reads `path`.
    pub fn read(path: &Path) -> Result<CsvTable> {
        let p = path.display().to_string();
        let err = |problem: String| AnalysisError::Csv {
            path: p.clone(),
            problem,
        };
        let mut r = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            // Exported tables open with a `# caption` line.
            .comment(Some(b'#'))
            .from_path(path)
            .map_err(|e| err(e.to_string()))?;
        let headers: Vec<String> = r
            .headers()
            .map_err(|e| err(e.to_string()))?
            .iter()
            .map(str::to_string)
            .collect();
        let mut rows = Vec::new();
        for rec in r.records() {
            let rec = rec.map_err(|e| err(e.to_string()))?;
            rows.push(rec.iter().map(str::to_string).collect());
        }
        Ok(CsvTable {
            path: p,
            headers,
            rows,
        })
    }

    /// Number of data rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether there are no data rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    fn index(&self, col: &str) -> Result<usize> {
        self.headers
            .iter()
            .position(|h| h == col)
            .ok_or_else(|| AnalysisError::Csv {
                path: self.path.clone(),
                problem: format!("no column `{col}` (columns: {})", self.headers.join(", ")),
            })
    }

    /// The text cells of column `col`.
    pub fn strings(&self, col: &str) -> Result<Vec<String>> {
        let i = self.index(col)?;
        Ok(self
            .rows
            .iter()
            .map(|r| r.get(i).cloned().unwrap_or_default())
            .collect())
    }

    /// Column `col` as numbers; row numbers in errors count data rows from 1
    /// (the header is line 1 of the file, data row r is line r + 1).
    pub fn numbers(&self, col: &str) -> Result<Vec<f64>> {
        self.parsed(col, "a finite number", |c| {
            c.parse::<f64>().ok().filter(|v| v.is_finite())
        })
    }

    /// Column `col` as non-negative integers (seeds, factor levels).
    pub fn integers(&self, col: &str) -> Result<Vec<u64>> {
        self.parsed(col, "a non-negative integer", |c| c.parse::<u64>().ok())
    }

    /// Every cell of column `col` through `parse`; a cell it rejects is an
    /// error naming the column, the row and what was `expected`.
    fn parsed<T>(
        &self,
        col: &str,
        expected: &str,
        parse: impl Fn(&str) -> Option<T>,
    ) -> Result<Vec<T>> {
        let i = self.index(col)?;
        self.rows
            .iter()
            .enumerate()
            .map(|(r, row)| {
                let cell = row.get(i).map(String::as_str).unwrap_or("");
                parse(cell).ok_or_else(|| AnalysisError::Csv {
                    path: self.path.clone(),
                    problem: format!("column `{col}`, row {}: `{cell}` is not {expected}", r + 1),
                })
            })
            .collect()
    }

    /// The file's name, for messages.
    pub fn path(&self) -> &str {
        &self.path
    }
}
