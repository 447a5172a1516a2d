//! The one error type of every config, scenario and message-file loader in the workspace: a value
//! that broke a rule, named by the file it came from, its dotted field and the rule.
//!
//! ```
//! use trocar_shared::FieldError;
//! let e = FieldError::new("max_age_ms", "must be > 0 (got -1)").under("trocar").in_file("daemon.toml");
//! assert_eq!(e.to_string(), "daemon.toml: trocar.max_age_ms: must be > 0 (got -1)");
//! ```

use std::fmt;
use std::path::{Path, PathBuf};

/// A value in a config, scenario or message file that broke a rule: the file (when it came from
/// one), the dotted field, the rule.
///
/// Displayed as `FILE: FIELD: RULE`, leaving out the parts that are empty (no file: a value
/// built in memory; no field: the file as a whole, e.g. it cannot be read).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldError {
    /// The file the value was read from (`None`: parsed from text or built in memory).
    pub file: Option<PathBuf>,
    /// Dotted path of the field, e.g. `udp.ports.trocar_estimate` or `nurse[0].force_n`; empty
    /// when the error is about the whole file.
    pub field: String,
    /// What is wrong, e.g. `must be 1..=65535`.
    pub rule: String,
}

impl FieldError {
    /// `field` broke `rule` (no file yet: a loader adds it with [`FieldError::in_file`]).
    pub fn new(field: impl Into<String>, rule: impl Into<String>) -> Self {
        FieldError {
            file: None,
            field: field.into(),
            rule: rule.into(),
        }
    }

    /// The error came from file `path` (kept if a file is already set: the innermost file wins,
    /// e.g. a transport config named by a daemon config).
    #[must_use]
    pub fn in_file(mut self, path: impl AsRef<Path>) -> Self {
        if self.file.is_none() {
            self.file = Some(path.as_ref().to_path_buf());
        }
        self
    }

    /// The field lies inside table `prefix`: `field` becomes `prefix.field` (`prefix` alone if
    /// the field was empty; unchanged if `prefix` is empty).
    #[must_use]
    pub fn under(mut self, prefix: &str) -> Self {
        if !prefix.is_empty() {
            self.field = if self.field.is_empty() {
                prefix.to_string()
            } else {
                format!("{prefix}.{}", self.field)
            };
        }
        self
    }

    /// File `path` could not be read: no field, the OS error as the rule.
    pub fn read(path: impl AsRef<Path>, error: &std::io::Error) -> Self {
        FieldError::new("", error.to_string()).in_file(path)
    }

    /// A TOML parse (or deserialisation) error of `text`: the field is the dotted key of the
    /// line toml's error points at (`[section]` + key; the section alone on a header line), or
    /// for a missing key the table that lacks it; empty if toml gives no position (or the
    /// top-level table lacks a key). The rule is toml's message.
    pub fn from_toml(text: &str, error: &toml::de::Error) -> Self {
        let missing = error.message().starts_with("missing field");
        let field = error
            .span()
            .map(|s| {
                let (section, key) = toml_position(text, s.start);
                match key {
                    Some(key) if !missing => section.map_or(key.clone(), |s| format!("{s}.{key}")),
                    _ => section.unwrap_or_default(),
                }
            })
            .unwrap_or_default();
        FieldError::new(field, error.message().trim())
    }
}

/// `Err(FieldError::new(field, rule))`.
pub fn fail<T>(field: impl Into<String>, rule: impl Into<String>) -> Result<T, FieldError> {
    Err(FieldError::new(field, rule))
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let file = self.file.as_ref().map(|p| p.display().to_string()).unwrap_or_default();
        let mut first = true;
        for part in [file.as_str(), self.field.as_str(), self.rule.as_str()] {
            if part.is_empty() {
                continue;
            }
            if !first {
                f.write_str(": ")?;
            }
            f.write_str(part)?;
            first = false;
        }
        Ok(())
    }
}

impl std::error::Error for FieldError {}

/// The dotted key path of the TOML line containing byte `offset`: the nearest `[section]`
/// header above it joined with the key before `=`; the section itself on a header line; empty
/// if neither is found.
pub fn toml_key_at(text: &str, offset: usize) -> String {
    match toml_position(text, offset) {
        (Some(section), Some(key)) => format!("{section}.{key}"),
        (section, key) => key.or(section).unwrap_or_default(),
    }
}

/// The table of the TOML line containing byte `offset` (the header on a header line, else the
/// nearest one above; `None` at top level) and the key of that line (`None` on a header line or
/// a line without a key).
fn toml_position(text: &str, offset: usize) -> (Option<String>, Option<String>) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let line_start = text[..offset].rfind('\n').map_or(0, |i| i + 1);
    let line = text[line_start..].lines().next().unwrap_or("").trim();
    let header = |l: &str| l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
    if line.starts_with('[') {
        return (Some(header(line)), None);
    }
    let section = text[..line_start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(header);
    let key = line.split('=').next().unwrap_or("").trim();
    (section, (!key.is_empty()).then(|| key.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_leaves_out_the_empty_parts() {
        let e = FieldError::new("udp.ports.command", "must be 1..=65535");
        assert_eq!(e.to_string(), "udp.ports.command: must be 1..=65535");
        let e = e.in_file("/etc/trocar/transport.toml");
        assert_eq!(
            e.to_string(),
            "/etc/trocar/transport.toml: udp.ports.command: must be 1..=65535"
        );
        let e = FieldError::new("", "No such file or directory (os error 2)").in_file("a.toml");
        assert_eq!(e.to_string(), "a.toml: No such file or directory (os error 2)");
        assert_eq!(FieldError::new("x", "").to_string(), "x");
        assert_eq!(fail::<()>("f", "r").unwrap_err(), FieldError::new("f", "r"));
    }

    #[test]
    fn in_file_keeps_the_first_file() {
        let e = FieldError::new("f", "r").in_file("inner.toml").in_file("outer.toml");
        assert_eq!(e.file.as_deref(), Some(Path::new("inner.toml")));
        assert_eq!(e.to_string(), "inner.toml: f: r");
    }

    #[test]
    fn under_prefixes_the_dotted_field() {
        let e = FieldError::new("udp.ports.command", "r").under("transport");
        assert_eq!(e.field, "transport.udp.ports.command");
        assert_eq!(FieldError::new("", "r").under("robot").field, "robot");
        assert_eq!(FieldError::new("kd[3]", "r").under("").field, "kd[3]");
        let e = FieldError::new("robot.q0", "r").under("situation[7]").in_file("s.toml");
        assert_eq!(e.to_string(), "s.toml: situation[7].robot.q0: r");
    }

    #[test]
    fn read_and_toml_errors_name_what_they_can() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
        let e = FieldError::read("x.toml", &io);
        assert_eq!((e.field.as_str(), e.rule.as_str()), ("", "gone"));
        assert_eq!(e.to_string(), "x.toml: gone");
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        #[serde(deny_unknown_fields)]
        struct S {
            a: Option<u8>,
            t: Option<T>,
        }
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        #[serde(deny_unknown_fields)]
        struct T {
            b: Option<u8>,
        }
        let text = "a = 1\n[t]\nb = \"x\"\n";
        let e = FieldError::from_toml(text, &toml::from_str::<S>(text).unwrap_err());
        assert_eq!(e.field, "t.b");
        assert!(e.rule.starts_with("invalid type"), "{e}");
        let text = "a = 300\n";
        assert_eq!(
            FieldError::from_toml(text, &toml::from_str::<S>(text).unwrap_err()).field,
            "a"
        );
        let text = "a = 1\n[t]\nc = 2\n";
        let e = FieldError::from_toml(text, &toml::from_str::<S>(text).unwrap_err());
        assert_eq!(
            (e.field.as_str(), e.rule.as_str()),
            ("t.c", "unknown field `c`, expected `b`")
        );
        // A missing key names the table that lacks it, not the line toml points at.
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct R {
            a: u8,
            b: u8,
        }
        let text = "a = 1\n";
        let e = FieldError::from_toml(text, &toml::from_str::<R>(text).unwrap_err());
        assert_eq!((e.field.as_str(), e.rule.as_str()), ("", "missing field `b`"));
    }
}
