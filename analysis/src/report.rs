//! A results table, and its CSV and LaTeX forms: what a paper takes away.
//!
//! Cells keep their numbers (a mean ± s.d. stays two numbers), so the CSV
//! is machine-readable (`x_mean`, `x_sd` columns) while LaTeX prints
//! `$0.592{\pm}0.031$` in the paper's own style (`tabular` with `\hline`).

use serde::Serialize;

use crate::describe::MeanSd;

/// One cell.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Cell {
    /// Text (a condition's label).
    Text(String),
    /// A count.
    Count(i64),
    /// A number.
    Number(f64),
    /// Mean ± s.d. across seeds.
    MeanSd(MeanSd),
    /// Nothing to report (no episode qualified).
    Missing,
}

/// A column: its CSV name, its LaTeX heading, and digits for numbers.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Column {
    /// CSV header (a mean ± s.d. column writes `{key}_mean`, `{key}_sd`).
    pub key: String,
    /// LaTeX heading.
    pub heading: String,
    /// Digits after the decimal point.
    pub digits: usize,
    /// Holds mean ± s.d. cells: two CSV columns even when every cell is
    /// missing, so the CSV's columns do not depend on the data.
    pub mean_sd: bool,
}

impl Column {
    /// A column of text, counts or single numbers.
    pub fn new(key: &str, heading: &str, digits: usize) -> Column {
        Column {
            key: key.into(),
            heading: heading.into(),
            digits,
            mean_sd: false,
        }
    }

    /// A column of mean ± s.d. cells.
    pub fn mean_sd(key: &str, heading: &str, digits: usize) -> Column {
        Column {
            mean_sd: true,
            ..Column::new(key, heading, digits)
        }
    }
}

/// A table: a caption, columns and rows of cells.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Table {
    /// Short name (`summary`).
    pub name: String,
    /// Caption.
    pub caption: String,
    /// Columns.
    pub columns: Vec<Column>,
    /// Rows, each with one cell per column.
    pub rows: Vec<Vec<Cell>>,
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// `x` with `digits` decimals, never "-0.0".
fn fixed(x: f64, digits: usize) -> String {
    let t = format!("{x:.digits$}");
    if t.starts_with('-') && t[1..].chars().all(|c| c == '0' || c == '.') {
        t[1..].to_string()
    } else {
        t
    }
}

fn latex_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' | '%' | '$' | '#' | '_' | '{' | '}' => {
                out.push('\\');
                out.push(c);
            }
            '~' => out.push_str("\\textasciitilde{}"),
            '^' => out.push_str("\\textasciicircum{}"),
            '\\' => out.push_str("\\textbackslash{}"),
            _ => out.push(c),
        }
    }
    out
}

impl Table {
    /// Whether column `i` holds a mean ± s.d. in some row.
    fn is_mean_sd(&self, i: usize) -> bool {
        self.columns.get(i).is_some_and(|c| c.mean_sd)
            || self
                .rows
                .iter()
                .any(|r| matches!(r.get(i), Some(Cell::MeanSd(_))))
    }

    /// CSV: a header row, then one line per row; a mean ± s.d. column
    /// becomes two, an empty cell is empty.
    pub fn to_csv(&self) -> String {
        let mut header = Vec::new();
        for (i, c) in self.columns.iter().enumerate() {
            if self.is_mean_sd(i) {
                header.push(csv_field(&format!("{}_mean", c.key)));
                header.push(csv_field(&format!("{}_sd", c.key)));
            } else {
                header.push(csv_field(&c.key));
            }
        }
        let mut out = header.join(",") + "\n";
        for row in &self.rows {
            let mut cells = Vec::new();
            for (i, c) in self.columns.iter().enumerate() {
                let pair = self.is_mean_sd(i);
                match row.get(i).unwrap_or(&Cell::Missing) {
                    Cell::Text(s) => cells.push(csv_field(s)),
                    Cell::Count(n) => cells.push(n.to_string()),
                    Cell::Number(x) => cells.push(fixed(*x, c.digits + 2)),
                    Cell::MeanSd(m) => {
                        cells.push(fixed(m.mean, c.digits + 2));
                        cells.push(fixed(m.sd, c.digits + 2));
                    }
                    Cell::Missing => {
                        cells.push(String::new());
                        if pair {
                            cells.push(String::new());
                        }
                    }
                }
                if pair
                    && !matches!(
                        row.get(i),
                        Some(Cell::MeanSd(_)) | None | Some(Cell::Missing)
                    )
                {
                    // A plain value in a mean ± s.d. column has no s.d.
                    cells.push(String::new());
                }
            }
            out += &cells.join(",");
            out.push('\n');
        }
        out
    }

    /// A LaTeX `table` with a `tabular` (booktabs rules).
    pub fn to_latex(&self) -> String {
        let align: String = self
            .columns
            .iter()
            .enumerate()
            .map(|(i, _)| if i == 0 { 'l' } else { 'c' })
            .collect();
        let mut out = String::new();
        out += "\\begin{table}[t]\n\\centering\n";
        out += &format!("\\caption{{{}}}\n", latex_escape(&self.caption));
        // A label takes underscores as they are; anything else odd becomes '-'.
        let label: String = self
            .name
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '_' || c == ':' {
                    c
                } else {
                    '-'
                }
            })
            .collect();
        out += &format!("\\label{{tab:{label}}}\n");
        out += &format!("\\begin{{tabular}}{{{align}}}\n\\hline\n");
        let heads: Vec<String> = self.columns.iter().map(|c| c.heading.clone()).collect();
        out += &heads.join(" & ");
        out += " \\\\\n\\hline\n";
        for row in &self.rows {
            let cells: Vec<String> = self
                .columns
                .iter()
                .enumerate()
                .map(|(i, c)| match row.get(i).unwrap_or(&Cell::Missing) {
                    Cell::Text(s) => latex_escape(s),
                    Cell::Count(n) => n.to_string(),
                    Cell::Number(x) => fixed(*x, c.digits),
                    Cell::MeanSd(m) => {
                        format!(
                            "${}{{\\pm}}{}$",
                            fixed(m.mean, c.digits),
                            fixed(m.sd, c.digits)
                        )
                    }
                    Cell::Missing => "--".into(),
                })
                .collect();
            out += &cells.join(" & ");
            out += " \\\\\n";
        }
        out += "\\hline\n\\end{tabular}\n\\end{table}\n";
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> Table {
        Table {
            name: "summary".into(),
            caption: "CoT & tracking, 5 seeds".into(),
            columns: vec![
                Column::new("condition", "Condition", 0),
                Column::new("seeds", "$n$", 0),
                Column::mean_sd("cot", "CoT", 3),
            ],
            rows: vec![
                vec![
                    Cell::Text("Flat (baseline)".into()),
                    Cell::Count(5),
                    Cell::MeanSd(MeanSd {
                        mean: 0.59213,
                        sd: 0.0312,
                    }),
                ],
                vec![
                    Cell::Text("Slope, VB".into()),
                    Cell::Count(0),
                    Cell::Missing,
                ],
            ],
        }
    }

    #[test]
    fn csv_splits_mean_and_sd_and_quotes_commas() {
        let csv = table().to_csv();
        let mut t = table();
        t.rows.remove(0);
        // The header does not depend on whether any cell had a value.
        assert!(t.to_csv().starts_with("condition,seeds,cot_mean,cot_sd\n"));
        assert_eq!(
            csv,
            "condition,seeds,cot_mean,cot_sd\n\
             Flat (baseline),5,0.59213,0.03120\n\
             \"Slope, VB\",0,,\n"
        );
    }

    #[test]
    fn latex_prints_mean_pm_sd_and_escapes_text() {
        let tex = table().to_latex();
        assert!(
            tex.contains("\\caption{CoT \\& tracking, 5 seeds}"),
            "{tex}"
        );
        assert!(
            tex.contains("Flat (baseline) & 5 & $0.592{\\pm}0.031$ \\\\"),
            "{tex}"
        );
        assert!(tex.contains("Slope, VB & 0 & -- \\\\"), "{tex}");
        assert!(tex.starts_with("\\begin{table}") && tex.ends_with("\\end{table}\n"));
        assert!(tex.contains("\\label{tab:summary}"), "{tex}");
        // The paper's style: \hline rules, no booktabs.
        assert_eq!(tex.matches("\\hline").count(), 3, "{tex}");
        assert!(!tex.contains("rule"), "{tex}");
    }

    #[test]
    fn a_rounded_negative_zero_prints_as_zero() {
        assert_eq!(fixed(-0.0001, 1), "0.0");
        assert_eq!(fixed(-0.06, 1), "-0.1");
        assert_eq!(fixed(0.0, 2), "0.00");
    }
}
