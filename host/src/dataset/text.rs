//! Line-oriented parsing of numeric text files with errors that name the file and the line.

use anyhow::{bail, Context, Result};
use std::path::Path;

/// One non-comment, non-empty line of a numeric text file.
#[derive(Debug, Clone)]
pub struct NumLine {
    /// 1-based line number in the file.
    pub line: usize,
    /// The parsed values, all finite.
    pub values: Vec<f64>,
}

/// Reads a whole text file, naming it on failure.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

/// Splits `text` into numeric lines. Separators are whitespace and/or commas; lines starting
/// with `#` (after leading whitespace) and blank lines are skipped. An optional leading label
/// such as `P0:` is removed when `allow_label` is set. Every value must parse and be finite.
pub fn parse_numeric(path: &Path, text: &str, allow_label: bool) -> Result<Vec<NumLine>> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let mut s = raw.trim();
        if s.is_empty() || s.starts_with('#') {
            continue;
        }
        if allow_label {
            if let Some((head, rest)) = s.split_once(':') {
                if !head.trim().is_empty()
                    && head.trim().chars().all(|c| c.is_alphanumeric() || c == '_')
                {
                    s = rest.trim();
                }
            }
        }
        let mut values = Vec::new();
        for tok in s
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|t| !t.is_empty())
        {
            let v: f64 = tok.parse().map_err(|_| {
                anyhow::anyhow!("{}:{line_no}: '{tok}' is not a number", path.display())
            })?;
            if !v.is_finite() {
                bail!("{}:{line_no}: value '{tok}' is not finite", path.display());
            }
            values.push(v);
        }
        out.push(NumLine {
            line: line_no,
            values,
        });
    }
    Ok(out)
}

/// Like [`parse_numeric`] but also returns the label of each line (`P0` for `P0: ...`).
pub fn parse_labelled(path: &Path, text: &str) -> Result<Vec<(Option<String>, NumLine)>> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let s = raw.trim();
        if s.is_empty() || s.starts_with('#') {
            continue;
        }
        let (label, rest) = match s.split_once(':') {
            Some((h, r))
                if !h.trim().is_empty()
                    && h.trim().chars().all(|c| c.is_alphanumeric() || c == '_') =>
            {
                (Some(h.trim().to_string()), r)
            }
            _ => (None, s),
        };
        let mut parsed = parse_numeric(path, rest, false)?;
        let Some(mut nl) = parsed.pop() else {
            continue;
        };
        nl.line = i + 1;
        out.push((label, nl));
    }
    Ok(out)
}

/// Checks that every line holds exactly `n` values.
pub fn expect_columns(path: &Path, lines: &[NumLine], n: usize, what: &str) -> Result<()> {
    for l in lines {
        if l.values.len() != n {
            bail!(
                "{}:{}: expected {n} values ({what}), found {}",
                path.display(),
                l.line,
                l.values.len()
            );
        }
    }
    Ok(())
}

/// Checks that timestamps strictly increase.
pub fn expect_increasing(path: &Path, lines: &[usize], stamps: &[f64]) -> Result<()> {
    check_order(path, lines, stamps, true)
}

/// Checks that timestamps never decrease (repeated stamps allowed: real ground-truth files,
/// e.g. TUM fr2/desk, repeat a few after rounding to 0.1 ms).
pub fn expect_non_decreasing(path: &Path, lines: &[usize], stamps: &[f64]) -> Result<()> {
    check_order(path, lines, stamps, false)
}

fn check_order(path: &Path, lines: &[usize], stamps: &[f64], strict: bool) -> Result<()> {
    for k in 1..stamps.len() {
        let ok = if strict {
            stamps[k] > stamps[k - 1]
        } else {
            stamps[k] >= stamps[k - 1]
        };
        if !ok {
            bail!(
                "{}:{}: timestamp {} {} (previous {})",
                path.display(),
                lines.get(k).copied().unwrap_or(0),
                stamps[k],
                if strict {
                    "does not increase"
                } else {
                    "decreases"
                },
                stamps[k - 1]
            );
        }
    }
    Ok(())
}
