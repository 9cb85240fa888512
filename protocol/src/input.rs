//! The one error type for input files: a scenario, a bid matrix, a ward, a
//! patient card. Every error names the file, the field (when there is one)
//! and what was wrong with its value, on one line. Parsing only: the
//! processes read the files (`net::read_input`).

use std::fmt;
use std::path::{Path, PathBuf};

/// A file that could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct InputError {
    pub file: PathBuf,
    /// The field, as a path (`model.health.weights[2]`), when the error is
    /// about one.
    pub field: Option<String>,
    pub message: String,
}

impl InputError {
    /// An error about `field` of `file`.
    pub fn field(file: &Path, field: impl Into<String>, message: impl Into<String>) -> InputError {
        InputError {
            file: file.to_path_buf(),
            field: Some(field.into()),
            message: one_line(&message.into()),
        }
    }

    /// An error about the whole of `file` (it cannot be read, it is not the
    /// right kind of document).
    pub fn file(file: &Path, message: impl Into<String>) -> InputError {
        InputError {
            file: file.to_path_buf(),
            field: None,
            message: one_line(&message.into()),
        }
    }

    /// The same error about a field nested under `parent`
    /// (`health` under `model` is `model.health`).
    pub fn under(mut self, parent: &str) -> InputError {
        self.field = Some(match self.field {
            Some(f) if f.starts_with('[') => format!("{parent}{f}"),
            Some(f) => format!("{parent}.{f}"),
            None => parent.to_string(),
        });
        self
    }
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.field {
            Some(field) => write!(
                f,
                "{}: field `{field}`: {}",
                self.file.display(),
                self.message
            ),
            None => write!(f, "{}: {}", self.file.display(), self.message),
        }
    }
}

/// Collapses whitespace (a parser's multi-line message) onto one line.
pub fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Deserializes a JSON document into `T`, naming the field of the first
/// error by its path (`model.pathway[1]`).
pub fn from_json<T: serde::de::DeserializeOwned>(text: &str, file: &Path) -> Result<T, InputError> {
    let mut de = serde_json::Deserializer::from_str(text);
    let value: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        if path.is_empty() || path == "." {
            InputError::file(file, format!("not valid JSON for this file: {inner}"))
        } else {
            InputError::field(file, path, inner.to_string())
        }
    })?;
    de.end()
        .map_err(|e| InputError::file(file, format!("trailing text after the document: {e}")))?;
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Doc {
        a: u32,
        b: Vec<Inner>,
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        x: f64,
    }

    #[test]
    fn errors_name_the_file_and_the_field_path() {
        let f = Path::new("d.json");
        let cases: &[(&str, &str)] = &[
            (r#"{"a": "x", "b": []}"#, "d.json: field `a`: invalid type"),
            (
                r#"{"a": 1, "b": [{"x": 1}, {"x": true}]}"#,
                "field `b[1].x`",
            ),
            (r#"{"a": 1, "b": [], "c": 2}"#, "unknown field `c`"),
            (r#"{"a": 1}"#, "missing field `b`"),
            (r#"{"a": 1, "b": []} x"#, "trailing text"),
            ("[", "d.json:"),
        ];
        for (text, word) in cases {
            let msg = from_json::<Doc>(text, f).expect_err(text).to_string();
            assert!(msg.contains(word), "{text}: {msg}");
            assert!(!msg.contains('\n'), "{msg}");
        }
        let e = InputError::field(f, "[2]", "bad").under("weights");
        assert_eq!(e.to_string(), "d.json: field `weights[2]`: bad");
    }
}
