//! The text being validated, the errors it makes, and serde's messages in a TOML writer's words.

use std::collections::HashMap;
use std::ops::{Range, RangeInclusive};
use std::time::Duration;

use dock_detect::Pose;
use nalgebra::{Point2, Vector2};
use serde::de::DeserializeOwned;
use toml::Spanned;
use toml::de::DeTable;

use crate::error::{ConfigError, ErrorKind};
use crate::locate;
use crate::raw::RawPose;

pub(super) type Result<T> = std::result::Result<T, ConfigError>;

/// Longest timeout or period key (`api.max_verify_timeout_ms`, `scanner.cola2.*_ms`): an hour.
pub(super) const MAX_TIMEOUT_MS: u64 = 3_600_000;

/// The text being validated and its name, for building errors.
pub(super) struct Ctx<'a> {
    pub(super) text: &'a str,
    pub(super) origin: &'a str,
}

impl Ctx<'_> {
    pub(super) fn err(
        &self,
        span: Option<Range<usize>>,
        key: impl Into<String>,
        kind: ErrorKind,
    ) -> ConfigError {
        ConfigError {
            origin: self.origin.to_string(),
            location: span.map(|s| locate::location(self.text, s.start)),
            key: key.into(),
            kind: Box::new(kind),
        }
    }

    pub(super) fn line(&self, span: &Range<usize>) -> usize {
        locate::location(self.text, span.start).line
    }

    /// Parses the text as TOML into `T`, mapping syntax and schema errors to [`ConfigError`].
    pub(super) fn deserialize<T: DeserializeOwned>(&self) -> Result<T> {
        let (doc, errors) = DeTable::parse_recoverable(self.text);
        if let Some(e) = errors.first() {
            let span = e.span();
            let key = span
                .as_ref()
                .map(|s| {
                    // A broken table header names the table it was meant to open: the
                    // recovered document holds no key there, and the last key before it is
                    // the table above.
                    if let Some(header) = table_header_at(self.text, s.start) {
                        return header;
                    }
                    let key = locate::key_at(doc.get_ref(), s.start);
                    if key.is_empty() {
                        locate::key_before(doc.get_ref(), s.start)
                    } else {
                        key
                    }
                })
                .unwrap_or_default();
            return Err(self.err(span, key, ErrorKind::Syntax(e.message().to_string())));
        }
        toml::from_str(self.text).map_err(|e| {
            let span = e.span();
            let mut key = span
                .as_ref()
                .map(|s| locate::key_at(doc.get_ref(), s.start))
                .unwrap_or_default();
            // A missing key has no span of its own; the error points at the table that lacks
            // it, so name the key inside that table.
            if let Some(field) = missing_field(e.message()) {
                if !key.is_empty() {
                    key.push('.');
                }
                key.push_str(field);
            }
            self.err(span, key, ErrorKind::Schema(explain(e.message())))
        })
    }

    pub(super) fn finite(&self, v: &Spanned<f64>, key: &str) -> Result<f64> {
        let value = *v.get_ref();
        if value.is_finite() {
            Ok(value)
        } else {
            Err(self.err(Some(v.span()), key, ErrorKind::NotFinite { value }))
        }
    }

    pub(super) fn point(&self, v: &Spanned<[Spanned<f64>; 2]>, key: &str) -> Result<Point2<f64>> {
        let [x, y] = v.get_ref();
        Ok(Point2::new(
            self.finite(x, &format!("{key}[0]"))?,
            self.finite(y, &format!("{key}[1]"))?,
        ))
    }

    pub(super) fn pose(&self, v: &Spanned<RawPose>, key: &str) -> Result<Pose> {
        let p = v.get_ref();
        let x = self.finite(&p.x, &format!("{key}.x"))?;
        let y = self.finite(&p.y, &format!("{key}.y"))?;
        let yaw = self.finite(&p.yaw_deg, &format!("{key}.yaw_deg"))?;
        Ok(Pose::new(Vector2::new(x, y), yaw.to_radians()))
    }

    /// An optional integer key within `min..=max`, or `default` when absent; out of range,
    /// the error says `"{min} to {max}{unit}"` (so the words always match the check).
    pub(super) fn int(
        &self,
        v: &Option<Spanned<u64>>,
        key: &str,
        default: u64,
        (min, max): (u64, u64),
        unit: &'static str,
    ) -> Result<u64> {
        let Some(v) = v else { return Ok(default) };
        let value = *v.get_ref();
        if (min..=max).contains(&value) {
            Ok(value)
        } else {
            Err(self.err(
                Some(v.span()),
                key,
                ErrorKind::OutOfRange {
                    value: value.to_string(),
                    expected: format!("{min} to {max}{unit}"),
                },
            ))
        }
    }

    /// An optional integer key in milliseconds within `range`, or `default` when absent.
    pub(super) fn millis(
        &self,
        v: &Option<Spanned<u64>>,
        key: &str,
        default: u64,
        range: (u64, u64),
    ) -> Result<Duration> {
        self.int(v, key, default, range, " ms")
            .map(Duration::from_millis)
    }

    pub(super) fn name(&self, v: &Spanned<String>, key: &str) -> Result<String> {
        if v.get_ref().trim().is_empty() {
            Err(self.err(Some(v.span()), key, ErrorKind::EmptyName))
        } else {
            Ok(v.get_ref().clone())
        }
    }

    /// Checks that the list at `key` holds a number of entries within `bounds`: too few is
    /// placed at `span` (the whole list, when it has one), too many at the first entry past the
    /// limit. `what` owns the list; `[few, many]` name its entries in the two errors.
    pub(super) fn count<T>(
        &self,
        list: &[Spanned<T>],
        key: &str,
        span: Option<Range<usize>>,
        what: &'static str,
        [few, many]: [&'static str; 2],
        bounds: RangeInclusive<usize>,
    ) -> Result<()> {
        let (min, max) = bounds.into_inner();
        if list.len() < min {
            return Err(self.err(
                span,
                key,
                ErrorKind::TooFew {
                    what,
                    items: few,
                    min,
                    found: list.len(),
                },
            ));
        }
        if list.len() > max {
            return Err(self.err(
                Some(list[max].span()),
                format!("{key}[{max}]"),
                ErrorKind::TooMany {
                    what,
                    items: many,
                    max,
                    found: list.len(),
                },
            ));
        }
        Ok(())
    }

    /// A non-empty name not yet in `seen` (name → line of its first use), which it joins.
    pub(super) fn unique_name<'n>(
        &self,
        seen: &mut HashMap<&'n str, usize>,
        v: &'n Spanned<String>,
        key: &str,
        what: &'static str,
    ) -> Result<String> {
        let name = self.name(v, key)?;
        match seen.insert(v.get_ref(), self.line(&v.span())) {
            None => Ok(name),
            Some(first_line) => Err(self.err(
                Some(v.span()),
                key,
                ErrorKind::Duplicate {
                    what,
                    name,
                    first_line,
                },
            )),
        }
    }
}

/// serde's message in words a person writing TOML knows, with a suggestion for a misspelt key.
/// The name in the table header (`[codes`, `[[station.marker]`) on the line holding byte `at`,
/// if that line is a header.
pub(super) fn table_header_at(text: &str, at: usize) -> Option<String> {
    let at = at.min(text.len());
    let start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let end = text[start..].find('\n').map_or(text.len(), |i| start + i);
    let line = text[start..end].split('#').next()?.trim();
    let name = line.strip_prefix('[')?;
    let name = name.trim_start_matches('[').trim_end_matches(']').trim();
    (!name.is_empty()).then(|| name.to_string())
}

pub(super) fn explain(message: &str) -> String {
    // serde names Rust types; say what to write instead.
    let mut out = message
        .replace("expected u64", "expected a whole number, 0 or more")
        .replace("expected usize", "expected a whole number, 0 or more")
        .replace("expected f64", "expected a number")
        .replace("expected a sequence", "expected an array")
        .replace("expected a boolean", "expected true or false");
    if message.contains("invalid socket address syntax") || message.contains("invalid IP address") {
        out.push_str(
            "; write \"IP:PORT\" such as \"127.0.0.1:6060\" (an IPv4 address, and a port \
             0–65535)",
        );
    }
    if let Some(rest) = message.strip_prefix("unknown field `")
        && let Some((field, known)) = rest.split_once('`')
        && let Some(best) = closest(field, known.split('`').skip(1).step_by(2))
    {
        out.push_str(&format!("; did you mean `{best}`?"));
    }
    out
}

/// The candidate nearest `word`: the same key with its unit suffix (`yaw` → `yaw_deg`), or one
/// near enough by edit distance to be a typing slip.
pub(super) fn closest<'a>(
    word: &str,
    candidates: impl Iterator<Item = &'a str>,
) -> Option<&'a str> {
    let candidates: Vec<&str> = candidates.collect();
    let with_unit = candidates.iter().find(|c| {
        c.strip_prefix(word)
            .is_some_and(|unit| ["_deg", "_ms", "_m"].contains(&unit))
    });
    if let Some(c) = with_unit {
        return Some(c);
    }
    let limit = (word.chars().count() / 3).max(1);
    candidates
        .into_iter()
        .map(|c| (edit_distance(word, c), c))
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// Levenshtein distance (insertions, deletions, substitutions), by characters.
pub(super) fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let up = row[j + 1];
            row[j + 1] = (diag + usize::from(ca != *cb)).min(up + 1).min(row[j] + 1);
            diag = up;
        }
    }
    row[b.len()]
}

/// The message of a serde "missing field" error names the field in backticks.
pub(super) fn missing_field(message: &str) -> Option<&str> {
    message
        .strip_prefix("missing field `")
        .and_then(|rest| rest.split('`').next())
}
