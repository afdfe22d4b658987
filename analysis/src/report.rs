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
    /// Which value is best, set in bold in LaTeX as the paper does.
    pub best: Option<Best>,
    /// Rows compared for "best" are those equal in every grouping column
    /// (e.g. the commanded speed).
    pub grouping: bool,
}

/// Which end of a column is best.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Best {
    /// The lowest (CoT, work, tracking error).
    Lower,
    /// The highest (survival, symmetry).
    Higher,
}

impl Column {
    /// A column of text, counts or single numbers.
    pub fn new(key: &str, heading: &str, digits: usize) -> Column {
        Column {
            key: key.into(),
            heading: heading.into(),
            digits,
            mean_sd: false,
            best: None,
            grouping: false,
        }
    }

    /// Bold the lowest value of each group in LaTeX.
    pub fn lower_is_better(self) -> Column {
        Column {
            best: Some(Best::Lower),
            ..self
        }
    }

    /// Bold the highest value of each group in LaTeX.
    pub fn higher_is_better(self) -> Column {
        Column {
            best: Some(Best::Higher),
            ..self
        }
    }

    /// Compare rows for "best" only within equal values of this column.
    pub fn grouping(self) -> Column {
        Column {
            grouping: true,
            ..self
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

    /// (row, column) of each best value: per column with a [`Best`], the
    /// extreme mean within each group of rows equal in the grouping
    /// columns; ties are all bold, and a group of one row has no best.
    fn best_cells(&self) -> Vec<(usize, usize)> {
        let value = |c: &Cell| match c {
            Cell::Number(x) => Some(*x),
            Cell::MeanSd(m) => Some(m.mean),
            _ => None,
        };
        let key = |row: &Vec<Cell>| -> String {
            self.columns
                .iter()
                .enumerate()
                .filter(|(_, c)| c.grouping)
                .map(|(i, _)| format!("{:?}", row.get(i)))
                .collect::<Vec<_>>()
                .join("|")
        };
        let mut out = Vec::new();
        for (i, col) in self.columns.iter().enumerate() {
            let Some(best) = col.best else { continue };
            let mut groups: std::collections::BTreeMap<String, Vec<(usize, f64)>> =
                std::collections::BTreeMap::new();
            for (r, row) in self.rows.iter().enumerate() {
                // Compared as printed, so a tie in the last digit is a tie.
                if let Some(v) = row.get(i).and_then(value).filter(|v| v.is_finite()) {
                    let shown: f64 = fixed(v, col.digits).parse().unwrap_or(v);
                    groups.entry(key(row)).or_default().push((r, shown));
                }
            }
            for members in groups.values().filter(|m| m.len() > 1) {
                let pick = members.iter().map(|m| m.1);
                let target = match best {
                    Best::Lower => pick.fold(f64::INFINITY, f64::min),
                    Best::Higher => pick.fold(f64::NEG_INFINITY, f64::max),
                };
                out.extend(members.iter().filter(|m| m.1 == target).map(|m| (m.0, i)));
            }
        }
        out
    }

    /// A LaTeX `table` with a `tabular` in the paper's style: `\hline`
    /// rules, `$m{\pm}s$` cells, the best of each group in bold.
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
        let best = self.best_cells();
        for (r, row) in self.rows.iter().enumerate() {
            let cells: Vec<String> = self
                .columns
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    let bold = best.contains(&(r, i));
                    match row.get(i).unwrap_or(&Cell::Missing) {
                        Cell::Text(s) => latex_escape(s),
                        Cell::Count(n) => n.to_string(),
                        Cell::Number(x) if bold => format!("\\textbf{{{}}}", fixed(*x, c.digits)),
                        Cell::Number(x) => fixed(*x, c.digits),
                        Cell::MeanSd(m) => {
                            let (mean, sd) = (fixed(m.mean, c.digits), fixed(m.sd, c.digits));
                            if bold {
                                format!("$\\mathbf{{{mean}{{\\pm}}{sd}}}$")
                            } else {
                                format!("${mean}{{\\pm}}{sd}$")
                            }
                        }
                        Cell::Missing => "--".into(),
                    }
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

    #[test]
    fn latex_bolds_the_best_value_of_each_group() {
        let m = |mean: f64| Cell::MeanSd(MeanSd { mean, sd: 0.01 });
        let t = Table {
            name: "t".into(),
            caption: String::new(),
            columns: vec![
                Column::new("condition", "Condition", 0),
                Column::new("speed", "v", 1).grouping(),
                Column::mean_sd("cot", "CoT", 2).lower_is_better(),
                Column::new("survival", "Surv.", 2).higher_is_better(),
            ],
            rows: vec![
                vec![
                    Cell::Text("A".into()),
                    Cell::Number(0.5),
                    m(0.60),
                    Cell::Number(0.9),
                ],
                vec![
                    Cell::Text("B".into()),
                    Cell::Number(0.5),
                    m(0.55),
                    Cell::Number(0.9),
                ],
                vec![
                    Cell::Text("A".into()),
                    Cell::Number(1.0),
                    m(0.50),
                    Cell::Number(1.0),
                ],
                vec![
                    Cell::Text("B".into()),
                    Cell::Number(1.0),
                    m(0.52),
                    Cell::Number(0.8),
                ],
            ],
        };
        let tex = t.to_latex();
        // Per speed: B's CoT at 0.5 m/s, A's at 1.0 m/s; survival ties at 0.5 are both bold.
        assert!(
            tex.contains("B & 0.5 & $\\mathbf{0.55{\\pm}0.01}$ & \\textbf{0.90}"),
            "{tex}"
        );
        assert!(
            tex.contains("A & 0.5 & $0.60{\\pm}0.01$ & \\textbf{0.90}"),
            "{tex}"
        );
        assert!(
            tex.contains("A & 1.0 & $\\mathbf{0.50{\\pm}0.01}$ & \\textbf{1.00}"),
            "{tex}"
        );
        assert!(tex.contains("B & 1.0 & $0.52{\\pm}0.01$ & 0.80"), "{tex}");
        // CSV is unchanged by emphasis.
        assert!(!t.to_csv().contains("textbf"));
    }
}
