//! Scene errors that point at the file, line, column and key, say why, and suggest the closest
//! valid key.

use std::fmt;
use std::sync::Arc;

/// An error in a scene file.
#[derive(Debug, Clone, thiserror::Error, miette::Diagnostic)]
#[error("{file}:{line}:{column}: `{key}`: {reason}{}", suggestion_text(.suggestion))]
pub struct SceneError {
    /// The scene file.
    pub file: String,
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub column: usize,
    /// Dotted key path (`fields[0].decay_rate`), or `(document)`.
    pub key: String,
    /// What is wrong.
    pub reason: String,
    /// The closest valid key or name, when one is close.
    pub suggestion: Option<String>,
    #[source_code]
    src: miette::NamedSource<Arc<str>>,
    #[label("here")]
    span: miette::SourceSpan,
}

fn suggestion_text(s: &Option<String>) -> String {
    match s {
        Some(s) => format!(" (did you mean `{s}`?)"),
        None => String::new(),
    }
}

impl SceneError {
    /// An error at byte range `span` of `text`.
    pub fn at(
        file: &str,
        text: &Arc<str>,
        span: std::ops::Range<usize>,
        key: impl Into<String>,
        reason: impl Into<String>,
    ) -> Self {
        let (line, column) = line_col(text, span.start);
        Self {
            file: file.to_string(),
            line,
            column,
            key: key.into(),
            reason: reason.into(),
            suggestion: None,
            src: miette::NamedSource::new(file, text.clone()),
            span: (span.start, span.end.saturating_sub(span.start).max(1)).into(),
        }
    }

    /// Adds a suggestion.
    pub fn suggest(mut self, s: Option<String>) -> Self {
        self.suggestion = s;
        self
    }
}

/// 1-based line and column (in characters) of byte offset `pos`.
pub fn line_col(text: &str, pos: usize) -> (usize, usize) {
    let pos = pos.min(text.len());
    let before = &text[..pos];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// Levenshtein distance.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, &cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + (ca != cb) as usize).min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// The candidate closest to `word`, if it is close enough to be a likely typo.
pub fn closest<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<String> {
    let mut best: Option<(usize, &str)> = None;
    for c in candidates {
        let d = edit_distance(&word.to_lowercase(), &c.to_lowercase());
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, c));
        }
    }
    best.filter(|(d, c)| *d <= 2.max(c.len() / 3)).map(|(_, c)| c.to_string())
}

/// The candidates listed in a serde "unknown field/variant" message: "expected one of `a`, `b`"
/// or "expected `a` or `b`".
pub fn expected_in_message(msg: &str) -> Vec<String> {
    let Some(i) = msg.find("expected") else { return Vec::new() };
    msg[i..].split('`').skip(1).step_by(2).map(str::to_string).collect()
}

/// The word quoted first in a serde message ("unknown field `alpah`").
pub fn first_quoted(msg: &str) -> Option<String> {
    msg.split('`').nth(1).map(str::to_string)
}

/// A plain error with no position (a missing file, say).
#[derive(Debug, Clone, thiserror::Error)]
pub struct FileError {
    /// The file.
    pub file: String,
    /// What went wrong.
    pub reason: String,
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.file, self.reason)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_distances_and_suggestions() {
        assert_eq!(line_col("ab\ncde\nf", 4), (2, 2));
        assert_eq!(edit_distance("alpah", "alpha"), 2);
        assert_eq!(closest("alpah", ["alpha", "beta", "insert_size"]), Some("alpha".into()));
        assert_eq!(closest("zzzzzz", ["alpha", "beta"]), None);
        let m = "unknown field `alpah`, expected one of `alpha`, `alpha_boundary`";
        assert_eq!(expected_in_message(m), ["alpha", "alpha_boundary"]);
        assert_eq!(first_quoted(m).as_deref(), Some("alpah"));
        let e = SceneError::at("s.toml", &Arc::from("a = 1\nb = 2\n"), 6..7, "b", "no").suggest(Some("a".into()));
        assert_eq!(e.to_string(), "s.toml:2:1: `b`: no (did you mean `a`?)");
    }
}
