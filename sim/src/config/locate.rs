//! Where in a TOML file something is: the line of a byte offset and the dotted key whose
//! line holds it. The one locator of scene and sweep files, so that an error about either
//! names its file, line and key the same way.

use std::ops::Range;

use super::{ConfigError, KeyAt};

/// A TOML file being read: its name (for messages) and its text (for lines and keys).
#[derive(Debug, Clone, Copy)]
pub struct Source<'a> {
    /// File name, or `<built-in default>`.
    pub name: &'a str,
    /// The whole text.
    pub text: &'a str,
}

impl Source<'_> {
    /// 1-based line of byte `offset`.
    pub fn line_of(&self, offset: usize) -> usize {
        let end = offset.min(self.text.len());
        self.text[..end].bytes().filter(|&b| b == b'\n').count() + 1
    }

    /// The dotted key whose line holds byte `offset`: the `[section]` above it and the name
    /// left of the `=` (for a value spread over lines, the nearest line above with one).
    /// TOML's own errors carry only a span; this names the key they are about.
    pub fn key_near(&self, offset: usize) -> String {
        let end = offset.min(self.text.len());
        let line_end = self
            .text
            .get(end..)
            .and_then(|rest| rest.find('\n'))
            .map_or(self.text.len(), |k| end + k);
        let mut name = None;
        for line in self.text[..line_end].lines().rev() {
            let line = line.trim();
            if line.starts_with('#') {
                continue;
            }
            if let Some(header) = line.strip_prefix('[') {
                let section = header.trim_start_matches('[').split(']').next();
                let section = section.unwrap_or("").trim();
                return match name {
                    Some(n) => format!("{section}.{n}"),
                    None => section.to_string(),
                };
            }
            if name.is_none() {
                if let Some((key, _)) = line.split_once('=') {
                    name = Some(key.trim().trim_matches('"').to_string());
                }
            }
        }
        name.unwrap_or_default()
    }

    /// A TOML parse or type error at its line and key.
    pub fn toml_error(&self, e: &toml::de::Error) -> ConfigError {
        ConfigError {
            file: self.name.to_string(),
            line: e.span().map(|s| self.line_of(s.start)),
            key: e.span().map_or(String::new(), |s| self.key_near(s.start)),
            message: e.message().trim().to_string(),
        }
    }

    /// An error about `key`, at the line of `span` when the key is in the file.
    pub fn at(&self, span: Option<Range<usize>>, key: &str, message: String) -> ConfigError {
        ConfigError {
            file: self.name.to_string(),
            line: span.map(|s| self.line_of(s.start)),
            key: key.to_string(),
            message,
        }
    }

    /// `key` with the line of `span`; an empty span (`0..0`) marks a defaulted key.
    pub fn key_at(&self, key: &str, span: Range<usize>) -> KeyAt {
        KeyAt {
            key: key.to_string(),
            line: (span.end > 0).then(|| self.line_of(span.start)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key_of(text: &str, needle: &str) -> String {
        let source = Source { name: "t", text };
        source.key_near(text.find(needle).unwrap())
    }

    #[test]
    fn keys_are_found_under_their_table_and_across_lines() {
        let text = "scene = \"a\"\n[axes]\nzeta = \"x\"\n# note = 1\nseeds = [\n  1,\n  -2,\n]\n";
        assert_eq!(key_of(text, "\"x\""), "axes.zeta");
        assert_eq!(key_of(text, "\"a\""), "scene");
        // A value spread over lines belongs to the key above it, past comments.
        assert_eq!(key_of(text, "-2"), "axes.seeds");
        assert_eq!(key_of(text, "[axes]"), "axes");
    }

    #[test]
    fn lines_count_from_one() {
        let source = Source {
            name: "t",
            text: "a = 1\nb = 2\n",
        };
        assert_eq!(source.line_of(0), 1);
        assert_eq!(source.line_of(6), 2);
        assert_eq!(source.line_of(1000), 3);
    }
}
