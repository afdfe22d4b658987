//! A results table, and its CSV and LaTeX forms: what a paper takes away.
//!
//! Cells keep their numbers (a mean ± s.d. stays two numbers), so the CSV
//! is machine-readable (`x_mean`, `x_sd` columns) while LaTeX prints
//! `$0.592{\pm}0.031$` in the paper's own style (`tabular` with `\hline`).
//!
//! The paper's appendix tables need a little more than a grid: significance
//! stars as superscripts (Table appd1), the s.d. on a line of its own (Table
//! appd2), the proposed condition's label in bold, an italic summary row
//! ("Full vs. baseline") and footnote rows under the closing rule. Those are
//! [`Cell::Marked`], [`Cell::Percent`], [`SdLayout`], [`RowStyle`] and
//! [`Table::notes`]; p-values the stars stand for stay in CSV-only columns.

use std::collections::BTreeMap;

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
    /// A percentage change: signed, one decimal in LaTeX as the paper
    /// prints them (`$-6.8\%$`, `$+8.2\%$`), three in CSV; `{"percent": x}`
    /// in JSON, so that a reader can tell it from the column's own unit.
    #[serde(serialize_with = "percent_json")]
    Percent(f64),
    /// A value with a LaTeX superscript, e.g. significance stars
    /// (`$0.4222^{*}$`); CSV writes the value alone.
    Marked {
        /// The value.
        value: Box<Cell>,
        /// The superscript (printed only when not empty).
        mark: String,
    },
    /// A value LaTeX prints in this column whose data is in a column of
    /// its own: Table appd1's "Full vs. baseline" percentages, which the
    /// paper prints under the CoT columns but which are not CoTs. Empty in
    /// CSV and `null` in JSON, where that other column holds the value.
    LatexOnly(#[serde(serialize_with = "null_json")] Box<Cell>),
    /// Nothing to report (no episode qualified).
    Missing,
}

fn null_json<S: serde::Serializer>(_: &Cell, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_none()
}

fn percent_json<S: serde::Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    use serde::ser::SerializeMap;
    let mut m = s.serialize_map(Some(1))?;
    m.serialize_entry("percent", x)?;
    m.end()
}

impl Cell {
    /// The value a cell is compared and written by: a marked cell's value.
    fn inner(&self) -> &Cell {
        match self {
            Cell::Marked { value, .. } => value.inner(),
            c => c,
        }
    }

    /// `value` with significance stars for `p` (none above 0.05).
    pub fn starred(value: Cell, p: Option<f64>) -> Cell {
        let mark = p.map(crate::ttest::stars).unwrap_or_default();
        Cell::Marked {
            value: Box::new(value),
            mark: mark.to_string(),
        }
    }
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
    /// Written to CSV only (the p-values behind LaTeX's stars).
    pub csv_only: bool,
    /// Where LaTeX prints a mean ± s.d. cell's s.d.
    pub sd_layout: SdLayout,
    /// Left-aligned in LaTeX (text), else centred; the first column always is.
    pub left: bool,
    /// LaTeX prints a run of equal cells in consecutive rows once, as
    /// `\multirow{n}{*}{…}` (Table hardware's AMP level; needs the
    /// `multirow` package, as the paper loads it).
    pub multirow: bool,
    /// LaTeX writes a percentage as `$+4.5$\%`, the sign and number as
    /// math and the percent sign after it, as most of the paper's tables do
    /// (tilt sweep, sim2real, hardware); else `$+4.5\%$` (Table appd1).
    pub percent_outside: bool,
}

/// Where LaTeX prints the s.d. of a mean ± s.d. cell (CSV always has both).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub enum SdLayout {
    /// `$0.592{\pm}0.031$`.
    #[default]
    Inline,
    /// On a second line under the row, `${\pm}0.031$` (Table appd2).
    Below,
    /// The mean alone (Table appd1 prints means with stars).
    Hidden,
}

/// How LaTeX sets a row.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum RowStyle {
    /// The proposed condition: its label in bold.
    Highlight,
    /// A derived row ("Full vs. baseline"): every cell in italics, and not
    /// a candidate for a column's best value.
    Summary,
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
            csv_only: false,
            sd_layout: SdLayout::Inline,
            left: false,
            multirow: false,
            percent_outside: false,
        }
    }

    /// Left-aligned in LaTeX.
    pub fn left(self) -> Column {
        Column { left: true, ..self }
    }

    /// A run of equal cells printed once, spanning its rows (`\multirow`).
    pub fn multirow(self) -> Column {
        Column {
            multirow: true,
            ..self
        }
    }

    /// Percentages as `$+4.5$\%` (see [`Column::percent_outside`]).
    pub fn percent_outside(self) -> Column {
        Column {
            percent_outside: true,
            ..self
        }
    }

    /// Only in the CSV form (LaTeX shows it otherwise, e.g. as stars).
    pub fn csv_only(self) -> Column {
        Column {
            csv_only: true,
            ..self
        }
    }

    /// Print the s.d. of this column's cells as `layout` says in LaTeX.
    pub fn sd(self, layout: SdLayout) -> Column {
        Column {
            sd_layout: layout,
            ..self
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
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Table {
    /// Short name (`summary`).
    pub name: String,
    /// Caption.
    pub caption: String,
    /// Columns.
    pub columns: Vec<Column>,
    /// Rows, each with one cell per column.
    pub rows: Vec<Vec<Cell>>,
    /// LaTeX styles of some rows, by row index.
    pub styles: BTreeMap<usize, RowStyle>,
    /// Footnotes under the closing rule, as LaTeX (e.g. what the stars
    /// mean); not in the CSV.
    pub notes: Vec<String>,
    /// Rows that LaTeX sets a `\hline` above (groups of rows).
    pub rules: Vec<usize>,
    /// (row, column) of cells LaTeX sets in bold by the table's own rule
    /// (Table hardware: a difference significant over the traversals),
    /// besides each column's [`Best`].
    pub emphasis: Vec<(usize, usize)>,
}

/// `s` with each control character (a NUL, a line break) as a space: the
/// form user text takes where a format has no place for them (a CSV
/// comment line, SVG text).
pub fn without_control_chars(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect()
}

/// A CSV field (RFC 4180): quoted when it holds a separator, a quote or a
/// line break of either kind (a bare carriage return ends a record for
/// Python's csv and pandas).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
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

/// LaTeX for the symbols our captions and labels use, so that the output
/// compiles under pdflatex without Unicode input support.
const SYMBOLS: [(char, &str); 17] = [
    ('±', "$\\pm$"),
    ('×', "$\\times$"),
    ('°', "$^{\\circ}$"),
    ('−', "$-$"),
    ('–', "--"),
    ('θ', "$\\theta$"),
    ('σ', "$\\sigma$"),
    ('β', "$\\beta$"),
    ('η', "$\\eta$"),
    ('ω', "$\\omega$"),
    ('π', "$\\pi$"),
    ('Δ', "$\\Delta$"),
    ('⁺', "$^{+}$"),
    ('⁻', "$^{-}$"),
    ('≥', "$\\geq$"),
    ('→', "$\\rightarrow$"),
    ('∈', "$\\in$"),
];

/// Text as LaTeX: special characters escaped, the symbols of [`SYMBOLS`]
/// as math, control characters (a NUL, a line break) as spaces, and "vs. "
/// with the inter-word space the paper writes after it (`vs.\ `). This is
/// the only way user text (labels, names) reaches LaTeX: nothing in its
/// output is a command the text asked for.
pub fn latex_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for (i, c) in s.char_indices() {
        if let Some((_, tex)) = SYMBOLS.iter().find(|(u, _)| *u == c) {
            out.push_str(tex);
            continue;
        }
        if c == ' ' && s[..i].ends_with("vs.") {
            out.push_str("\\ ");
            continue;
        }
        match c {
            '&' | '%' | '$' | '#' | '_' | '{' | '}' => {
                out.push('\\');
                out.push(c);
            }
            '~' => out.push_str("\\textasciitilde{}"),
            '^' => out.push_str("\\textasciicircum{}"),
            '\\' => out.push_str("\\textbackslash{}"),
            c if c.is_control() => out.push(' '),
            _ => out.push(c),
        }
    }
    out
}

/// A standalone LaTeX document of exported tables (each [`Table::to_latex`]),
/// with the packages their output needs: `graphicx` (tables wider than the
/// column are shrunk to it) and `multirow` (Table hardware). Each table
/// starts a page, so that no number of them runs out of float slots.
pub fn latex_document(tables: &[&str]) -> String {
    let mut out = String::from(
        "\\documentclass{article}\n\\usepackage{graphicx}\n\\usepackage{multirow}\n\\begin{document}\n",
    );
    for t in tables {
        out += t;
        out += "\\clearpage\n";
    }
    out += "\\end{document}\n";
    out
}

impl Table {
    /// Whether column `i` holds a mean ± s.d. in some row.
    fn is_mean_sd(&self, i: usize) -> bool {
        self.columns.get(i).is_some_and(|c| c.mean_sd)
            || self
                .rows
                .iter()
                .any(|r| matches!(r.get(i).map(Cell::inner), Some(Cell::MeanSd(_))))
    }

    /// CSV: the caption as one `# ` comment line (it names the episodes a
    /// table reads; `pandas.read_csv(f, comment="#")`), a header row, then
    /// one line per row; a mean ± s.d. column becomes two, an empty cell is
    /// empty. Marks and LaTeX styles are not data and are left out; CSV-only
    /// columns are in.
    pub fn to_csv(&self) -> String {
        let caption = without_control_chars(&self.caption);
        let comment = if caption.trim().is_empty() {
            String::new()
        } else {
            format!("# {}\n", caption.trim())
        };
        comment + &self.data_csv()
    }

    /// The CSV without its caption line.
    pub fn data_csv(&self) -> String {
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
                let cell = row.get(i).map_or(&Cell::Missing, Cell::inner);
                match cell {
                    Cell::Text(s) => cells.push(csv_field(s)),
                    Cell::Count(n) => cells.push(n.to_string()),
                    Cell::Number(x) => cells.push(fixed(*x, c.digits + 2)),
                    Cell::Percent(x) => cells.push(fixed(*x, 3)),
                    Cell::MeanSd(m) => {
                        cells.push(fixed(m.mean, c.digits + 2));
                        cells.push(fixed(m.sd, c.digits + 2));
                    }
                    Cell::Missing | Cell::Marked { .. } | Cell::LatexOnly(_) => {
                        cells.push(String::new())
                    }
                }
                if pair && !matches!(cell, Cell::MeanSd(_)) {
                    // A plain value (or none) in a mean ± s.d. column has no s.d.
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
    /// columns; ties are all bold, a group of one row has no best, and
    /// summary rows do not compete.
    fn best_cells(&self) -> Vec<(usize, usize)> {
        let value = |c: &Cell| match c.inner() {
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
            let mut groups: BTreeMap<String, Vec<(usize, f64)>> = BTreeMap::new();
            for (r, row) in self.rows.iter().enumerate() {
                if self.styles.get(&r) == Some(&RowStyle::Summary) {
                    continue;
                }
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
                // A group whose values all tie has no best.
                if members.iter().all(|m| m.1 == target) {
                    continue;
                }
                out.extend(members.iter().filter(|m| m.1 == target).map(|m| (m.0, i)));
            }
        }
        out
    }

    /// One cell's LaTeX on the row's first line.
    fn latex_cell(cell: &Cell, column: &Column, bold: bool) -> String {
        let digits = column.digits;
        let math = |body: String| {
            if bold {
                format!("\\mathbf{{{body}}}")
            } else {
                body
            }
        };
        match cell {
            Cell::Text(s) if bold => format!("\\textbf{{{}}}", latex_escape(s)),
            Cell::Text(s) => latex_escape(s),
            Cell::Count(n) => n.to_string(),
            Cell::Number(x) if bold => format!("\\textbf{{{}}}", fixed(*x, digits)),
            Cell::Number(x) => fixed(*x, digits),
            Cell::Percent(x) => {
                let t = fixed(*x, 1);
                // A change carries its sign, as the paper prints them (+8.2%, −6.8%).
                let sign = if t.starts_with('-') || t == "0.0" {
                    ""
                } else {
                    "+"
                };
                if column.percent_outside {
                    format!("${}$\\%", math(format!("{sign}{t}")))
                } else {
                    format!("${}$", math(format!("{sign}{t}\\%")))
                }
            }
            Cell::MeanSd(m) => {
                let mean = fixed(m.mean, digits);
                match column.sd_layout {
                    SdLayout::Inline => {
                        format!(
                            "${}$",
                            math(format!("{mean}{{\\pm}}{}", fixed(m.sd, digits)))
                        )
                    }
                    SdLayout::Below | SdLayout::Hidden => format!("${}$", math(mean)),
                }
            }
            Cell::Marked { value, mark } => {
                let inner = Self::latex_cell(value, column, bold);
                if mark.is_empty() {
                    inner
                } else if let Some(body) = inner.strip_prefix('$').and_then(|b| b.strip_suffix('$'))
                {
                    format!("${body}^{{{mark}}}$")
                } else {
                    format!("{inner}$^{{{mark}}}$")
                }
            }
            Cell::LatexOnly(value) => Self::latex_cell(value, column, bold),
            Cell::Missing => "--".into(),
        }
    }

    /// A LaTeX `table` with a `tabular` in the paper's style: `\hline`
    /// rules, `$m{\pm}s$` cells, the best of each group in bold, row
    /// styles, and the notes as `\multicolumn` rows under the last rule.
    pub fn to_latex(&self) -> String {
        let shown: Vec<usize> = (0..self.columns.len())
            .filter(|&i| !self.columns[i].csv_only)
            .collect();
        let align: String = shown
            .iter()
            .enumerate()
            .map(|(k, &i)| {
                if k == 0 || self.columns[i].left {
                    'l'
                } else {
                    'c'
                }
            })
            .collect();
        let mut out = String::new();
        out += "\\begin{table}[!t]\n\\footnotesize\n";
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
        out += &format!("\\label{{tab:{label}}}\n\\centering\n");
        // Shrunk to the column when wider, as papers do (graphicx); a table
        // that fits keeps its size.
        out += "\\resizebox{\\ifdim\\width>\\columnwidth\\columnwidth\\else\\width\\fi}{!}{%\n";
        out += &format!("\\begin{{tabular}}{{{align}}}\n\\hline\n");
        let heads: Vec<&str> = shown
            .iter()
            .map(|&i| self.columns[i].heading.as_str())
            .collect();
        out += &heads.join(" & ");
        out += " \\\\\n\\hline\n";
        let mut best = self.best_cells();
        best.extend(&self.emphasis);
        let missing = Cell::Missing;
        // Per multirow column and row: how many rows its cell spans (0 for
        // a row inside a run, which prints nothing).
        let span = |i: usize, r: usize| -> usize {
            let cell = |r: usize| self.rows.get(r).and_then(|row| row.get(i));
            if r > 0 && cell(r - 1) == cell(r) && !self.rules.contains(&r) {
                return 0;
            }
            (r + 1..self.rows.len())
                .take_while(|&k| cell(k) == cell(r) && !self.rules.contains(&k))
                .count()
                + 1
        };
        for (r, row) in self.rows.iter().enumerate() {
            if self.rules.contains(&r) {
                out += "\\hline\n";
            }
            let style = self.styles.get(&r);
            let cells: Vec<String> = shown
                .iter()
                .map(|&i| {
                    let cell = row.get(i).unwrap_or(&missing);
                    let bold = best.contains(&(r, i))
                        || (style == Some(&RowStyle::Highlight) && matches!(cell, Cell::Text(_)));
                    let mut tex = Self::latex_cell(cell, &self.columns[i], bold);
                    if self.columns[i].multirow {
                        match span(i, r) {
                            0 => tex.clear(),
                            1 => {}
                            n => tex = format!("\\multirow{{{n}}}{{*}}{{{tex}}}"),
                        }
                    }
                    if style == Some(&RowStyle::Summary) && !tex.is_empty() {
                        format!("\\textit{{{tex}}}")
                    } else {
                        tex
                    }
                })
                .collect();
            out += &cells.join(" & ");
            out += " \\\\\n";
            // The s.d. line of columns that print it below.
            let below: Vec<String> = shown
                .iter()
                .map(|&i| match row.get(i).map(Cell::inner) {
                    Some(Cell::MeanSd(m)) if self.columns[i].sd_layout == SdLayout::Below => {
                        format!("${{\\pm}}{}$", fixed(m.sd, self.columns[i].digits))
                    }
                    _ => String::new(),
                })
                .collect();
            if below.iter().any(|c| !c.is_empty()) {
                out += &below.join(" & ");
                out += " \\\\\n";
            }
        }
        out += "\\hline\n";
        for note in &self.notes {
            out += &format!(
                "\\multicolumn{{{}}}{{l}}{{\\footnotesize {note}}} \\\\\n",
                shown.len()
            );
        }
        out += "\\end{tabular}%\n}\n\\end{table}\n";
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Strings a hostile or careless client can put in a label or a name.
    const HOSTILE: [&str; 9] = [
        "\\input{/etc/passwd}",
        "a\u{0}input{/etc/passwd}",
        "a\u{0}\\input{/etc/passwd}",
        "x\r\ny, \"z\"",
        "only\rcarriage",
        "$\\immediate\\write18{ls}$",
        "^^5cinput{x}",
        "tab\there\u{7}bell",
        "vs. \\def\\x{}",
    ];

    /// The control sequences `latex_escape` itself writes; a test fails on
    /// any other, so no label can name a command of its own.
    const OWN_COMMANDS: [&str; 16] = [
        "textbackslash",
        "textasciitilde",
        "textasciicircum",
        "pm",
        "times",
        "circ",
        "theta",
        "sigma",
        "beta",
        "eta",
        "omega",
        "pi",
        "Delta",
        "geq",
        "rightarrow",
        "in",
    ];

    #[test]
    fn hostile_text_reaches_latex_as_text_only() {
        for h in HOSTILE {
            let tex = latex_escape(h);
            let mut chars = tex.chars().peekable();
            while let Some(c) = chars.next() {
                assert!(!c.is_control(), "{h:?} → {tex:?}");
                if c != '\\' {
                    continue;
                }
                let mut name = String::new();
                while let Some(&n) = chars.peek().filter(|n| n.is_ascii_alphabetic()) {
                    name.push(n);
                    chars.next();
                }
                if name.is_empty() {
                    let next = chars.next();
                    assert!(
                        matches!(next, Some('&' | '%' | '$' | '#' | '_' | '{' | '}' | ' ')),
                        "{h:?} → {tex:?}: \\{next:?}"
                    );
                } else {
                    assert!(
                        OWN_COMMANDS.contains(&name.as_str()),
                        "{h:?} → {tex:?}: \\{name}"
                    );
                }
            }
        }
        assert_eq!(latex_escape("Flat vs. Slope"), "Flat vs.\\ Slope");
    }

    #[test]
    fn hostile_text_round_trips_through_csv() {
        let mut t = table();
        t.rows = HOSTILE
            .iter()
            .map(|h| vec![Cell::Text(h.to_string()), Cell::Number(1.0), Cell::Missing])
            .collect();
        t.columns.truncate(3);
        t.caption = "two\nlines, \"quoted\"\r\u{0}".into();
        let csv_text = t.to_csv();
        assert!(
            csv_text.starts_with("# two lines, \"quoted\"\ncondition,"),
            "{csv_text}"
        );
        let mut r = csv::ReaderBuilder::new()
            .comment(Some(b'#'))
            .from_reader(csv_text.as_bytes());
        let back: Vec<String> = r.records().map(|rec| rec.unwrap()[0].to_string()).collect();
        assert_eq!(back, HOSTILE.map(String::from), "{csv_text}");
        let tex = t.to_latex();
        assert!(!tex.contains("\\input"), "{tex}");
    }

    /// Where pdflatex is installed (or `PDWLAB_LATEX_TESTS=1` demands it, as
    /// `.ci/run` does): hostile labels compile, and as text only — a label
    /// `\input{secret}` beside a file `secret.tex` leaves the file unread.
    #[test]
    fn hostile_labels_compile_under_pdflatex_as_text() {
        let demanded = std::env::var("PDWLAB_LATEX_TESTS").as_deref() == Ok("1");
        let found = std::process::Command::new("pdflatex")
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success());
        if !found {
            assert!(!demanded, "PDWLAB_LATEX_TESTS=1 but pdflatex is missing");
            eprintln!("skipped: no pdflatex here");
            return;
        }
        let dir = std::env::temp_dir().join(format!("pdwlab-latex-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("secret.tex"), "SECRET\n").unwrap();
        let mut t = table();
        t.rows = HOSTILE
            .iter()
            .chain(&["\\input{secret}", "\\input secret"])
            .map(|h| vec![Cell::Text(h.to_string()), Cell::Count(5), Cell::Missing])
            .collect();
        t.caption = HOSTILE.join(" ");
        // Equal counts in every row: one \multirow, which needs its package.
        t.columns[1] = t.columns[1].clone().multirow();
        let tex = t.to_latex();
        assert!(tex.contains("\\multirow{11}{*}{5}"), "{tex}");
        std::fs::write(dir.join("doc.tex"), latex_document(&[&tex])).unwrap();
        let out = std::process::Command::new("pdflatex")
            .args([
                "-interaction=nonstopmode",
                "-halt-on-error",
                "-no-shell-escape",
            ])
            .arg("doc.tex")
            .current_dir(&dir)
            .output()
            .unwrap();
        let log = std::fs::read_to_string(dir.join("doc.log")).unwrap_or_default();
        assert!(out.status.success(), "{tex}\n{log}");
        assert!(!log.contains("secret.tex"), "a label was executed: {log}");
        assert!(dir.join("doc.pdf").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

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
            ..Default::default()
        }
    }

    #[test]
    fn csv_splits_mean_and_sd_and_quotes_commas() {
        let csv = table().data_csv();
        let mut t = table();
        t.rows.remove(0);
        // The header does not depend on whether any cell had a value.
        assert!(
            t.data_csv()
                .starts_with("condition,seeds,cot_mean,cot_sd\n")
        );
        // The caption leads as one comment line.
        assert!(
            t.to_csv()
                .starts_with("# CoT & tracking, 5 seeds\ncondition,seeds,cot_mean,cot_sd\n")
        );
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
        // Symbols become LaTeX math, so pdflatex needs no Unicode input.
        assert_eq!(
            latex_escape("CoT⁺ ± s.d., 5° tilt, Δ ≥ 0"),
            "CoT$^{+}$ $\\pm$ s.d., 5$^{\\circ}$ tilt, $\\Delta$ $\\geq$ 0"
        );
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
            ..Default::default()
        };
        let tex = t.to_latex();
        // Per speed: B's CoT at 0.5 m/s, A's at 1.0 m/s; survival ties at
        // 0.5 m/s, so neither is bold (a group that all ties has no best).
        assert!(
            tex.contains("B & 0.5 & $\\mathbf{0.55{\\pm}0.01}$ & 0.90"),
            "{tex}"
        );
        assert!(tex.contains("A & 0.5 & $0.60{\\pm}0.01$ & 0.90"), "{tex}");
        assert!(
            tex.contains("A & 1.0 & $\\mathbf{0.50{\\pm}0.01}$ & \\textbf{1.00}"),
            "{tex}"
        );
        assert!(tex.contains("B & 1.0 & $0.52{\\pm}0.01$ & 0.80"), "{tex}");
        // CSV is unchanged by emphasis.
        assert!(!t.to_csv().contains("textbf"));
    }

    /// The paper's Table appd1 from its own numbers (s.d.s are not printed
    /// there, so any will do).
    fn appd1() -> Table {
        let speeds = ["0.5", "1.0", "1.5", "2.0"];
        let mut columns = vec![Column::new("condition", "Condition", 0)];
        for v in speeds {
            columns.push(
                Column::mean_sd(&format!("cot_{v}"), &format!("{v}~m/s"), 4)
                    .lower_is_better()
                    .sd(SdLayout::Hidden),
            );
            columns.push(Column::new(&format!("p_{v}"), "", 4).csv_only());
            columns.push(Column::new(&format!("change_pct_{v}"), "", 1).csv_only());
        }
        let data: [(&str, [(f64, &str); 4]); 5] = [
            (
                "Flat (baseline)",
                [(0.4463, ""), (0.4487, ""), (0.5017, ""), (0.5791, "")],
            ),
            (
                "Flat + VB",
                [(0.4508, ""), (0.4491, ""), (0.4861, ""), (0.5579, "")],
            ),
            (
                "Flat + VB + PW",
                [(0.4260, ""), (0.4222, "*"), (0.4553, "*"), (0.5103, "**")],
            ),
            (
                "Slope + VB",
                [(0.4404, ""), (0.4392, ""), (0.4765, ""), (0.5339, "*")],
            ),
            (
                "Slope + VB + PW",
                [
                    (0.4161, "***"),
                    (0.4051, "***"),
                    (0.4356, "**"),
                    (0.4910, "***"),
                ],
            ),
        ];
        let p_of = |mark: &str| match mark {
            "***" => 0.0005,
            "**" => 0.005,
            "*" => 0.02,
            _ => 0.2,
        };
        let mut rows: Vec<Vec<Cell>> = data
            .iter()
            .map(|(label, cells)| {
                let mut row = vec![Cell::Text(label.to_string())];
                for (mean, mark) in cells {
                    row.push(Cell::starred(
                        Cell::MeanSd(MeanSd {
                            mean: *mean,
                            sd: 0.01,
                        }),
                        Some(p_of(mark)),
                    ));
                    row.push(Cell::Number(p_of(mark)));
                    row.push(Cell::Missing);
                }
                row
            })
            .collect();
        let mut summary = vec![Cell::Text("Full vs. baseline".into())];
        for k in 0..4 {
            let (b, f) = (data[0].1[k].0, data[4].1[k].0);
            let change = Cell::Percent(100.0 * (f - b) / b);
            summary.push(Cell::LatexOnly(Box::new(change.clone())));
            summary.push(Cell::Missing);
            summary.push(change);
        }
        rows.push(summary);
        Table {
            name: "appd1".into(),
            caption: "Cost of Transport, Sagittal Task (Mean ± S.D., 5 Seeds)".into(),
            columns,
            rows,
            styles: BTreeMap::from([(4, RowStyle::Highlight), (5, RowStyle::Summary)]),
            notes: vec![
                "$^{*}p<0.05$, $^{**}p<0.01$, $^{***}p<0.001$ (paired $t$-test vs.\\ baseline)."
                    .into(),
            ],
            ..Default::default()
        }
    }

    fn tabular(tex: &str) -> &str {
        let a = tex.find("\\begin{tabular}").unwrap();
        let b = tex.find("\\end{tabular}").unwrap() + "\\end{tabular}".len();
        &tex[a..b]
    }

    #[test]
    fn appd1_renders_as_the_paper_prints_it() {
        let t = appd1();
        let golden = include_str!("../tests/golden/appd1_tabular.tex");
        assert_eq!(format!("{}\n", tabular(&t.to_latex())), golden);
        // The CSV keeps the s.d.s and the p-values behind the stars, and
        // the summary row's percentages in columns of their own (not in
        // the CoT columns, where LaTeX prints them).
        let csv = t.data_csv();
        let mut lines = csv.lines();
        assert_eq!(
            lines.next(),
            Some(
                "condition,cot_0.5_mean,cot_0.5_sd,p_0.5,change_pct_0.5,\
                 cot_1.0_mean,cot_1.0_sd,p_1.0,change_pct_1.0,\
                 cot_1.5_mean,cot_1.5_sd,p_1.5,change_pct_1.5,\
                 cot_2.0_mean,cot_2.0_sd,p_2.0,change_pct_2.0"
            )
        );
        assert_eq!(
            lines.nth(2),
            Some(
                "Flat + VB + PW,0.426000,0.010000,0.200000,,0.422200,0.010000,0.020000,,\
                 0.455300,0.010000,0.020000,,0.510300,0.010000,0.005000,"
            )
        );
        assert_eq!(
            lines.nth(2),
            Some("Full vs. baseline,,,,-6.767,,,,-9.717,,,,-13.175,,,,-15.213")
        );
        assert!(!csv.contains("textit") && !csv.contains('*'));
        // JSON keeps the marks and tells a percentage from the column's unit.
        let json = serde_json::to_value(&t).unwrap();
        assert_eq!(json["rows"][2][4]["mark"], "*", "{}", json["rows"][2]);
        assert_eq!(json["rows"][2][4]["value"]["mean"], 0.4222);
        assert!(json["rows"][5][1].is_null(), "{}", json["rows"][5]);
        assert!((json["rows"][5][3]["percent"].as_f64().unwrap() + 6.767).abs() < 1e-3);
    }

    #[test]
    fn appd2_renders_the_sd_on_a_second_line_as_the_paper_does() {
        let heads = [
            "$1.0\\,\\mathrm{CoT}^{+}$",
            "$1.0\\,\\mathrm{CoT}^{-}$",
            "$2.0\\,\\mathrm{CoT}^{+}$",
            "$2.0\\,\\mathrm{CoT}^{-}$",
        ];
        let mut columns = vec![Column::new("condition", "Condition", 0)];
        for (k, h) in heads.iter().enumerate() {
            let c = Column::mean_sd(&format!("c{k}"), h, 4).sd(SdLayout::Below);
            // The paper bolds the best CoT⁺ only.
            columns.push(if k % 2 == 0 { c.lower_is_better() } else { c });
        }
        let data: [(&str, [(f64, f64); 4]); 5] = [
            (
                "Flat (baseline)",
                [
                    (0.3274, 0.0065),
                    (0.1213, 0.0053),
                    (0.4229, 0.0205),
                    (0.1562, 0.0095),
                ],
            ),
            (
                "Flat + VB",
                [
                    (0.3250, 0.0083),
                    (0.1241, 0.0031),
                    (0.4022, 0.0202),
                    (0.1557, 0.0099),
                ],
            ),
            (
                "Flat + VB + PW",
                [
                    (0.3003, 0.0152),
                    (0.1219, 0.0029),
                    (0.3642, 0.0143),
                    (0.1461, 0.0037),
                ],
            ),
            (
                "Slope + VB",
                [
                    (0.3158, 0.0074),
                    (0.1234, 0.0053),
                    (0.3840, 0.0090),
                    (0.1499, 0.0020),
                ],
            ),
            (
                "Slope + VB + PW",
                [
                    (0.2837, 0.0029),
                    (0.1214, 0.0068),
                    (0.3454, 0.0076),
                    (0.1456, 0.0066),
                ],
            ),
        ];
        let rows = data
            .iter()
            .map(|(label, cells)| {
                let mut row = vec![Cell::Text(label.to_string())];
                row.extend(
                    cells
                        .iter()
                        .map(|&(mean, sd)| Cell::MeanSd(MeanSd { mean, sd })),
                );
                row
            })
            .collect();
        let t = Table {
            name: "appd2".into(),
            caption: String::new(),
            columns,
            rows,
            styles: BTreeMap::from([(4, RowStyle::Highlight)]),
            notes: vec![
                "Commanded speeds in m/s. VB: velocity band; PW: positive-work penalty.".into(),
            ],
            ..Default::default()
        };
        let golden = include_str!("../tests/golden/appd2_tabular.tex");
        assert_eq!(format!("{}\n", tabular(&t.to_latex())), golden);
    }
}
