//! The Markdown report the studies write into.

use std::fmt::Write;

/// Markdown text under construction.
pub struct Report {
    /// The text so far.
    pub text: String,
    /// The folder of its images, relative to the report (the report's file stem).
    plots: String,
}

impl Report {
    /// An empty report whose images are in the folder `plots` beside it.
    pub fn new(plots: &str) -> Report {
        Report {
            text: String::new(),
            plots: plots.to_string(),
        }
    }
    /// A heading of level `level`.
    pub fn heading(&mut self, level: usize, title: &str) {
        let _ = writeln!(self.text, "\n{} {title}\n", "#".repeat(level));
    }
    /// A paragraph.
    pub fn para(&mut self, text: &str) {
        let _ = writeln!(self.text, "{text}\n");
    }
    /// A table with a header row.
    pub fn table(&mut self, header: &[&str], rows: &[Vec<String>]) {
        let _ = writeln!(self.text, "| {} |", header.join(" | "));
        let _ = writeln!(self.text, "|{}", "---|".repeat(header.len()));
        for row in rows {
            let _ = writeln!(self.text, "| {} |", row.join(" | "));
        }
        self.text.push('\n');
    }
    /// An image of its plot folder.
    pub fn image(&mut self, alt: &str, file: &str) {
        let _ = writeln!(self.text, "![{alt}]({}/{file})\n", self.plots);
    }
}

/// A number in 3 significant figures (scientific when very small or large).
pub fn sig(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    if x == 0.0 {
        return "0".into();
    }
    let a = x.abs();
    if (1e-3..1e4).contains(&a) {
        let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
        format!("{x:.decimals$}")
    } else {
        format!("{x:.2e}")
    }
}
