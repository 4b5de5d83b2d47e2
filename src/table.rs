//! The one CSV policy of the offline tools, and tables as values rendered to Markdown and CSV.
//!
//! CSV policy (campaign `runs.csv`, compensation tables, report tables, sample series): the `csv`
//! crate writes every file, with `\n` line ends and a field quoted only when it must be (it holds
//! a comma, a quote or a line end; quotes are doubled). Floats of tables are written by
//! [`float`], Rust's shortest round-trip form (`0.1`, `1e-5`, `350.0`), so that a file read back
//! gives the same bits and two files of the same numbers compare byte for byte.
//!
//! A [`Table`] is built once, as a value: columns, sections and rows of [`Cell`]s, and rendered by
//! [`Table::markdown`] (a `##` title, a `###` heading per section, one Markdown table each) and
//! [`Table::csv`] (one header and every row of every section). A [`Cell::Versus`] holds our value
//! and the reference's: `ours / reference` in Markdown, and two CSV columns, ours in place and the
//! reference's in a `thesis_…` column after all of ours.
//!
//! This module knows no campaign, report or physics: it only lays out cells.

use std::io::Write;

/// A CSV writer of the policy: `\n` line ends, quoting only where needed.
pub fn csv_writer<W: Write>(w: W) -> csv::Writer<W> {
    csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .quote_style(csv::QuoteStyle::Necessary)
        .has_headers(false)
        .from_writer(w)
}

/// A CSV reader builder of the policy: a header line, and rows of any length (the callers name
/// a row with the wrong number of columns themselves).
pub fn csv_reader() -> csv::ReaderBuilder {
    let mut b = csv::ReaderBuilder::new();
    b.has_headers(true).flexible(true);
    b
}

/// One CSV record, without its line end.
pub fn csv_record<I, T>(fields: I) -> Result<String, csv::Error>
where
    I: IntoIterator<Item = T>,
    T: AsRef<[u8]>,
{
    let mut w = csv_writer(Vec::new());
    w.write_record(fields)?;
    let mut bytes = w
        .into_inner()
        .map_err(|e| csv::Error::from(e.into_error()))?;
    if bytes.last() == Some(&b'\n') {
        bytes.pop();
    }
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

/// A float in Rust's shortest round-trip form (`350.0`, `1e-5`, `NaN`).
pub fn float(x: f64) -> String {
    format!("{x:?}")
}

/// [`float`] for serde: `#[serde(serialize_with = "crate::table::serialize_float")]`.
pub fn serialize_float<S: serde::Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(&format_args!("{x:?}"))
}

/// A float in round-trip form, or an empty cell when there is none.
pub fn opt_float(x: Option<f64>) -> String {
    x.map(float).unwrap_or_default()
}

/// A float in round-trip form when finite, else an empty cell (no value).
pub fn finite_float(x: f64) -> String {
    opt_float(x.is_finite().then_some(x))
}

/// Markdown's mark of a missing value.
pub const MISSING: &str = "–";

/// A number as a Markdown table shows it: three decimals, or [`MISSING`] when not finite.
pub fn markdown_number(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3}")
    } else {
        MISSING.into()
    }
}

/// One cell of a [`Table`].
#[derive(Debug, Clone, PartialEq)]
pub enum Cell {
    /// Text, the same in both renderings (quoted in CSV as needed).
    Text(String),
    /// A count.
    Count(usize),
    /// A coordinate such as a frequency: `120.0` in CSV, `120` in Markdown.
    Key(f64),
    /// A value of ours: round-trip form in CSV, three decimals in Markdown; empty or
    /// [`MISSING`] when not finite.
    Value(f64),
    /// Our value beside the reference's text (`None` when the reference has none).
    Versus { ours: f64, thesis: Option<String> },
}

impl Cell {
    fn csv(&self) -> String {
        match self {
            Cell::Text(s) => s.clone(),
            Cell::Count(n) => n.to_string(),
            Cell::Key(x) => float(*x),
            Cell::Value(x) | Cell::Versus { ours: x, .. } => finite_float(*x),
        }
    }

    fn markdown(&self) -> String {
        match self {
            Cell::Text(s) => markdown_text(s),
            Cell::Count(n) => n.to_string(),
            Cell::Key(x) => format!("{x}"),
            Cell::Value(x) => markdown_number(*x),
            Cell::Versus { ours, thesis } => format!(
                "{} / {}",
                markdown_number(*ours),
                thesis.as_deref().map_or(MISSING.into(), markdown_text)
            ),
        }
    }
}

/// Text made safe for one Markdown table cell: `|` escaped, line ends as spaces.
fn markdown_text(s: &str) -> String {
    s.replace('|', "\\|").replace(['\r', '\n'], " ")
}

/// One column of a [`Table`].
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// The CSV header name (with its unit suffix).
    pub csv: String,
    /// The Markdown header; `None` for a column only the CSV has.
    pub markdown: Option<String>,
    /// Whether the column holds [`Cell::Versus`] cells: the CSV then has `thesis_<csv>` too.
    pub versus: bool,
}

impl Column {
    /// A column in both renderings.
    pub fn new(csv: &str, markdown: &str) -> Self {
        Self {
            csv: csv.into(),
            markdown: Some(markdown.into()),
            versus: false,
        }
    }

    /// A column only the CSV has (for example a key that the section heading names).
    pub fn csv_only(csv: &str) -> Self {
        Self {
            csv: csv.into(),
            markdown: None,
            versus: false,
        }
    }

    /// A column of ours beside the reference's.
    pub fn versus(csv: &str, markdown: &str) -> Self {
        Self {
            versus: true,
            ..Self::new(csv, markdown)
        }
    }
}

/// A group of rows under one `###` heading (or none).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Section {
    pub heading: Option<String>,
    pub rows: Vec<Vec<Cell>>,
}

/// A table as a value (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// The `##` title of the Markdown rendering.
    pub title: String,
    pub columns: Vec<Column>,
    pub sections: Vec<Section>,
}

impl Table {
    /// An empty table.
    pub fn new(title: impl Into<String>, columns: Vec<Column>) -> Self {
        Self {
            title: title.into(),
            columns,
            sections: Vec::new(),
        }
    }

    /// The Markdown rendering: `## title`, then per section a blank line, its `###` heading and
    /// a blank line when it has one, and its rows as a Markdown table.
    pub fn markdown(&self) -> String {
        let shown: Vec<usize> = (0..self.columns.len())
            .filter(|i| self.columns[*i].markdown.is_some())
            .collect();
        let line = |cells: Vec<String>| format!("| {} |\n", cells.join(" | "));
        let mut s = format!("## {}\n", self.title);
        for section in &self.sections {
            s.push('\n');
            if let Some(h) = &section.heading {
                s.push_str(&format!("### {h}\n\n"));
            }
            s.push_str(&line(
                shown
                    .iter()
                    .map(|i| self.columns[*i].markdown.clone().unwrap_or_default())
                    .collect(),
            ));
            s.push_str(&format!("|{}\n", "---|".repeat(shown.len())));
            for row in &section.rows {
                s.push_str(&line(
                    shown
                        .iter()
                        .map(|i| row.get(*i).map(Cell::markdown).unwrap_or_default())
                        .collect(),
                ));
            }
        }
        s
    }

    /// The CSV rendering: the header (our columns, then `thesis_…` for every versus column), and
    /// every row of every section.
    pub fn csv(&self) -> Result<String, csv::Error> {
        let versus: Vec<usize> = (0..self.columns.len())
            .filter(|i| self.columns[*i].versus)
            .collect();
        let mut w = csv_writer(Vec::new());
        let mut header: Vec<String> = self.columns.iter().map(|c| c.csv.clone()).collect();
        header.extend(
            versus
                .iter()
                .map(|i| format!("thesis_{}", self.columns[*i].csv)),
        );
        w.write_record(&header)?;
        for row in self.sections.iter().flat_map(|s| &s.rows) {
            let mut cells: Vec<String> = row.iter().map(Cell::csv).collect();
            cells.extend(versus.iter().map(|i| match row.get(*i) {
                Some(Cell::Versus {
                    thesis: Some(t), ..
                }) => t.clone(),
                _ => String::new(),
            }));
            w.write_record(&cells)?;
        }
        let bytes = w
            .into_inner()
            .map_err(|e| csv::Error::from(e.into_error()))?;
        Ok(String::from_utf8_lossy(&bytes).into_owned())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> Table {
        let mut t = Table::new(
            "Errors",
            vec![
                Column::csv_only("bearing"),
                Column::new("freq_rad_s", "freq (rad/s)"),
                Column::new("note", "note"),
                Column::versus("median_pct", "median (%)"),
                Column::csv_only("coverage_pct"),
            ],
        );
        t.sections.push(Section {
            heading: Some("Bearing soft".into()),
            rows: vec![
                vec![
                    Cell::Text("soft".into()),
                    Cell::Key(120.0),
                    Cell::Text("a, \"quoted\" | piped".into()),
                    Cell::Versus {
                        ours: 1.0 / 3.0,
                        thesis: Some("1.63".into()),
                    },
                    Cell::Value(95.5),
                ],
                vec![
                    Cell::Text("soft".into()),
                    Cell::Key(2750.5),
                    Cell::Text("plain".into()),
                    Cell::Versus {
                        ours: f64::NAN,
                        thesis: None,
                    },
                    Cell::Value(f64::INFINITY),
                ],
            ],
        });
        t
    }

    #[test]
    fn a_table_renders_to_markdown_with_sections_and_escaped_cells() {
        assert_eq!(
            table().markdown(),
            "## Errors\n\n### Bearing soft\n\n\
             | freq (rad/s) | note | median (%) |\n\
             |---|---|---|\n\
             | 120 | a, \"quoted\" \\| piped | 0.333 / 1.63 |\n\
             | 2750.5 | plain | – / – |\n"
        );
    }

    #[test]
    fn a_table_renders_to_csv_with_quoting_and_the_thesis_columns_last() {
        let csv = table().csv().unwrap();
        assert_eq!(
            csv,
            "bearing,freq_rad_s,note,median_pct,coverage_pct,thesis_median_pct\n\
             soft,120.0,\"a, \"\"quoted\"\" | piped\",0.3333333333333333,95.5,1.63\n\
             soft,2750.5,plain,,,\n"
        );
        // The csv crate reads it back to the same cells.
        let mut r = csv_reader().from_reader(csv.as_bytes());
        let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
        assert_eq!(&rows[0][2], "a, \"quoted\" | piped");
        assert_eq!(
            rows[0][3].parse::<f64>().unwrap().to_bits(),
            (1.0f64 / 3.0).to_bits()
        );
    }

    #[test]
    fn a_record_is_one_line_quoted_only_where_needed() {
        assert_eq!(csv_record(["a", "b c", "d;e"]).unwrap(), "a,b c,d;e");
        assert_eq!(
            csv_record(["x,y", "\"q\""]).unwrap(),
            "\"x,y\",\"\"\"q\"\"\""
        );
        assert_eq!(float(1e-5), "1e-5");
        assert_eq!(float(350.0), "350.0");
        assert_eq!(opt_float(None), "");
        assert_eq!(finite_float(f64::NAN), "");
    }
}
