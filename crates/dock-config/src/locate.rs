//! Turning byte spans of the TOML text into line:column and dotted keys.
//!
//! serde's errors from `toml` carry a byte span but not the key path in a public form, so the
//! key is recovered by walking the spanned document (`toml::de::DeTable`) for the deepest key or
//! value whose span holds the error's start.

use std::ops::Range;

use toml::de::{DeTable, DeValue};

use crate::error::Location;

/// Line and column (from 1, columns in characters) of byte `offset` in `text`.
pub(crate) fn location(text: &str, offset: usize) -> Location {
    let offset = offset.min(text.len());
    // A span never splits a character, but clamp to a boundary in case one does.
    let mut offset = offset;
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = text[line_start..offset].chars().count() + 1;
    Location { line, column }
}

/// The dotted key (e.g. `station[0].marker[1].faces[0].code`) of the deepest key or value in
/// `doc` whose span holds `at`; empty if none does.
pub(crate) fn key_at(doc: &DeTable<'_>, at: usize) -> String {
    let mut best: Vec<Segment> = Vec::new();
    let mut path = Vec::new();
    walk_table(doc, at, &mut path, &mut best);
    render(&best)
}

/// For syntax errors, whose place may hold no parsed key: the dotted key of the last key in
/// `doc` that starts at or before `at` (the table or key being written when the error came).
pub(crate) fn key_before(doc: &DeTable<'_>, at: usize) -> String {
    fn walk(
        value: &DeValue<'_>,
        at: usize,
        path: &mut Vec<Segment>,
        best: &mut (usize, Vec<Segment>),
    ) {
        match value {
            DeValue::Table(t) => {
                for (key, v) in t.iter() {
                    path.push(Segment::Key(key.get_ref().to_string()));
                    let start = key.span().start;
                    if start <= at && (start > best.0 || best.1.is_empty()) {
                        *best = (start, path.clone());
                    }
                    walk(v.get_ref(), at, path, best);
                    path.pop();
                }
            }
            DeValue::Array(a) => {
                for (i, item) in a.iter().enumerate() {
                    path.push(Segment::Index(i));
                    walk(item.get_ref(), at, path, best);
                    path.pop();
                }
            }
            _ => {}
        }
    }
    let mut best = (0, Vec::new());
    let mut path = Vec::new();
    walk(&DeValue::Table(doc.clone()), at, &mut path, &mut best);
    render(&best.1)
}

#[derive(Clone, Debug)]
enum Segment {
    Key(String),
    Index(usize),
}

fn contains(span: &Range<usize>, at: usize) -> bool {
    span.start <= at && at < span.end.max(span.start + 1)
}

fn walk_table(table: &DeTable<'_>, at: usize, path: &mut Vec<Segment>, best: &mut Vec<Segment>) {
    for (key, value) in table.iter() {
        path.push(Segment::Key(key.get_ref().to_string()));
        if (contains(&key.span(), at) || contains(&value.span(), at)) && path.len() > best.len() {
            *best = path.clone();
        }
        // Tables of an array of tables have spans covering only their header, so the walk does
        // not prune by span: it visits everything and keeps the deepest hit.
        walk_value(value.get_ref(), at, path, best);
        path.pop();
    }
}

fn walk_value(value: &DeValue<'_>, at: usize, path: &mut Vec<Segment>, best: &mut Vec<Segment>) {
    match value {
        DeValue::Table(t) => walk_table(t, at, path, best),
        DeValue::Array(a) => {
            for (i, item) in a.iter().enumerate() {
                path.push(Segment::Index(i));
                if contains(&item.span(), at) && path.len() > best.len() {
                    *best = path.clone();
                }
                walk_value(item.get_ref(), at, path, best);
                path.pop();
            }
        }
        _ => {}
    }
}

fn render(path: &[Segment]) -> String {
    let mut out = String::new();
    for seg in path {
        match seg {
            Segment::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(k);
            }
            Segment::Index(i) => {
                out.push('[');
                out.push_str(&i.to_string());
                out.push(']');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn location_counts_lines_and_characters() {
        let text = "a = 1\nbé = 2\n";
        assert_eq!(location(text, 0), Location { line: 1, column: 1 });
        let at = text.find("= 2").unwrap();
        assert_eq!(location(text, at), Location { line: 2, column: 4 });
        assert_eq!(location(text, text.len() + 10).line, 3);
    }

    #[test]
    fn key_at_finds_nested_array_items() {
        let text = "[[s]]\nname = \"x\"\n[[s.m]]\nf = [ { c = 1 }, { c = 2 } ]\n";
        let doc = DeTable::parse(text).unwrap();
        let at = text.find("c = 2").unwrap() + 4;
        assert_eq!(key_at(doc.get_ref(), at), "s[0].m[0].f[1].c");
        let at = text.find("\"x\"").unwrap();
        assert_eq!(key_at(doc.get_ref(), at), "s[0].name");
        assert_eq!(key_at(doc.get_ref(), text.len() + 5), "");
    }
}
