//! A span-aware reader over a parsed TOML document.
//!
//! Every value is looked up by key, and every error names the file, the line
//! and the dotted key path. Keys a reader never asked for are reported as
//! unknown, so a typo in a rig file cannot silently fall back to a default.
//! This module only interprets text it is given; it never opens files.

use std::cell::RefCell;
use std::collections::BTreeSet;
use std::ops::Range;

use toml::Spanned;
use toml::de::{DeTable, DeValue};

use super::error::ConfigError;

/// A physical check applied to a quantity after its unit is accepted.
#[derive(Debug, Clone, Copy)]
pub enum Check {
    /// Strictly greater than zero (masses, stiffnesses, lengths).
    Positive,
    /// Zero or more (damping coefficients that may be switched off).
    NonNegative,
    /// Inside the closed interval.
    Within(f64, f64),
    /// Any finite value.
    Finite,
}

impl Check {
    fn violation(self, v: f64) -> Option<String> {
        if !v.is_finite() {
            return Some("value must be finite".into());
        }
        match self {
            Check::Positive if v <= 0.0 => Some("must be positive".into()),
            Check::NonNegative if v < 0.0 => Some("must not be negative".into()),
            Check::Within(lo, hi) if !(lo..=hi).contains(&v) => Some(format!("must lie in [{lo}, {hi}]")),
            _ => None,
        }
    }
}

/// A parsed TOML document together with its file name and source text.
pub struct TomlDoc<'a> {
    file: String,
    src: &'a str,
    root: Spanned<DeTable<'a>>,
}

impl<'a> TomlDoc<'a> {
    /// Parses `src`; `file` is only used in error messages.
    pub fn parse(file: &str, src: &'a str) -> Result<Self, ConfigError> {
        let root = DeTable::parse(src).map_err(|e| ConfigError::Syntax {
            file: file.to_string(),
            line: e.span().map(|s| line_of(src, s.start)).unwrap_or(0),
            message: e.message().to_string(),
        })?;
        Ok(Self { file: file.to_string(), src, root })
    }

    /// The top-level table.
    pub fn root(&self) -> Section<'_, 'a> {
        Section {
            doc: self,
            prefix: String::new(),
            table: self.root.get_ref(),
            span: self.root.span(),
            used: RefCell::new(BTreeSet::new()),
        }
    }

    fn line(&self, span: &Range<usize>) -> usize {
        line_of(self.src, span.start)
    }
}

/// 1-based line number of a byte offset.
pub fn line_of(src: &str, offset: usize) -> usize {
    src.as_bytes()[..offset.min(src.len())].iter().filter(|&&b| b == b'\n').count() + 1
}

/// One table of a document; remembers which keys were read.
pub struct Section<'d, 'a> {
    doc: &'d TomlDoc<'a>,
    prefix: String,
    table: &'d DeTable<'a>,
    span: Range<usize>,
    used: RefCell<BTreeSet<String>>,
}

impl<'d, 'a> Section<'d, 'a> {
    fn path(&self, key: &str) -> String {
        if self.prefix.is_empty() { key.to_string() } else { format!("{}.{key}", self.prefix) }
    }

    fn lookup(&self, key: &str) -> Option<&'d Spanned<DeValue<'a>>> {
        self.used.borrow_mut().insert(key.to_string());
        self.table.iter().find(|(k, _)| k.get_ref().as_ref() == key).map(|(_, v)| v)
    }

    fn missing(&self, key: &str) -> ConfigError {
        ConfigError::Missing { file: self.doc.file.clone(), line: self.doc.line(&self.span), key: self.path(key) }
    }

    fn wrong_type(&self, key: &str, span: &Range<usize>, expected: &str, found: &DeValue) -> ConfigError {
        ConfigError::WrongType {
            file: self.doc.file.clone(),
            line: self.doc.line(span),
            key: self.path(key),
            expected: expected.to_string(),
            found: type_name(found).to_string(),
        }
    }

    /// The file this section came from.
    pub fn file(&self) -> &str {
        &self.doc.file
    }

    /// Whether `key` is present (marks it as read).
    pub fn has(&self, key: &str) -> bool {
        self.lookup(key).is_some()
    }

    /// Keys of this table in file order-independent (sorted) order.
    pub fn keys(&self) -> Vec<String> {
        self.table.iter().map(|(k, _)| k.get_ref().to_string()).collect()
    }

    /// A sub-table.
    pub fn table(&self, key: &str) -> Result<Section<'d, 'a>, ConfigError> {
        let v = self.lookup(key).ok_or_else(|| self.missing(key))?;
        match v.get_ref() {
            DeValue::Table(t) => Ok(Section {
                doc: self.doc,
                prefix: self.path(key),
                table: t,
                span: v.span(),
                used: RefCell::new(BTreeSet::new()),
            }),
            other => Err(self.wrong_type(key, &v.span(), "a table", other)),
        }
    }

    /// A string value.
    pub fn string(&self, key: &str) -> Result<String, ConfigError> {
        let v = self.lookup(key).ok_or_else(|| self.missing(key))?;
        match v.get_ref() {
            DeValue::String(s) => Ok(s.to_string()),
            other => Err(self.wrong_type(key, &v.span(), "a string", other)),
        }
    }

    /// A string value, or `None` when absent.
    pub fn opt_string(&self, key: &str) -> Result<Option<String>, ConfigError> {
        if self.lookup(key).is_some() { self.string(key).map(Some) } else { Ok(None) }
    }

    /// A positive integer, at most `max`.
    pub fn count(&self, key: &str, max: u64) -> Result<u64, ConfigError> {
        let v = self.lookup(key).ok_or_else(|| self.missing(key))?;
        match v.get_ref() {
            DeValue::Integer(i) => {
                let n = u64::from_str_radix(&i.as_str().replace('_', ""), i.radix()).ok();
                match n {
                    Some(n) if n >= 1 && n <= max => Ok(n),
                    _ => Err(self.non_physical(
                        key,
                        &v.span(),
                        i.as_str(),
                        "",
                        &format!("must be an integer in [1, {max}]"),
                    )),
                }
            }
            other => Err(self.wrong_type(key, &v.span(), "an integer", other)),
        }
    }

    fn non_physical(&self, key: &str, span: &Range<usize>, value: &str, unit: &str, why: &str) -> ConfigError {
        ConfigError::NonPhysical {
            file: self.doc.file.clone(),
            line: self.doc.line(span),
            key: self.path(key),
            value: format!("{value} {unit}").trim_end().to_string(),
            why: why.to_string(),
        }
    }

    /// A quantity written as `{ value = …, unit = "…", source = "…" }`.
    ///
    /// The unit must match `unit` exactly (no conversion: a rig file states
    /// SI units so that what is read is what is simulated), the source must
    /// be a non-empty string, and the value must pass `check`.
    pub fn quantity(&self, key: &str, unit: &str, check: Check) -> Result<f64, ConfigError> {
        let v = self.lookup(key).ok_or_else(|| self.missing(key))?;
        let DeValue::Table(_) = v.get_ref() else {
            return Err(self.wrong_type(key, &v.span(), "a table { value, unit, source }", v.get_ref()));
        };
        let q = self.table(key)?;
        let value = q.number("value")?;
        let found_unit = q.string("unit")?;
        let source = q.string("source")?;
        q.finish()?;
        if found_unit != unit {
            return Err(ConfigError::WrongUnit {
                file: self.doc.file.clone(),
                line: self.doc.line(&v.span()),
                key: self.path(key),
                found: found_unit,
                expected: unit.to_string(),
            });
        }
        if source.trim().is_empty() {
            return Err(self.non_physical(key, &v.span(), "", "", "source must name where the value comes from"));
        }
        if let Some(why) = check.violation(value) {
            return Err(self.non_physical(key, &v.span(), &value.to_string(), unit, &why));
        }
        Ok(value)
    }

    /// A string that must be one of `choices`.
    pub fn choice(&self, key: &str, choices: &[&str]) -> Result<String, ConfigError> {
        let s = self.string(key)?;
        if choices.contains(&s.as_str()) {
            return Ok(s);
        }
        let span = self.lookup(key).map(|v| v.span()).unwrap_or(self.span.clone());
        Err(ConfigError::UnknownName {
            file: self.doc.file.clone(),
            line: self.doc.line(&span),
            key: self.path(key),
            name: s,
            choices: choices.join(", "),
        })
    }

    /// An array of numbers (`nan` marks a value that is not given).
    pub fn numbers(&self, key: &str) -> Result<Vec<f64>, ConfigError> {
        let v = self.lookup(key).ok_or_else(|| self.missing(key))?;
        let DeValue::Array(items) = v.get_ref() else {
            return Err(self.wrong_type(key, &v.span(), "an array of numbers", v.get_ref()));
        };
        items
            .iter()
            .map(|item| match item.get_ref() {
                DeValue::Float(f) => f
                    .as_str()
                    .replace('_', "")
                    .parse::<f64>()
                    .map_err(|_| self.non_physical(key, &item.span(), f.as_str(), "", "not a number")),
                DeValue::Integer(i) => i64::from_str_radix(&i.as_str().replace('_', ""), i.radix())
                    .map(|n| n as f64)
                    .map_err(|_| self.non_physical(key, &item.span(), i.as_str(), "", "not a number")),
                other => Err(self.wrong_type(key, &item.span(), "a number", other)),
            })
            .collect()
    }

    /// An array of strings.
    pub fn strings(&self, key: &str) -> Result<Vec<String>, ConfigError> {
        let v = self.lookup(key).ok_or_else(|| self.missing(key))?;
        let DeValue::Array(items) = v.get_ref() else {
            return Err(self.wrong_type(key, &v.span(), "an array of strings", v.get_ref()));
        };
        items
            .iter()
            .map(|item| match item.get_ref() {
                DeValue::String(s) => Ok(s.to_string()),
                other => Err(self.wrong_type(key, &item.span(), "a string", other)),
            })
            .collect()
    }

    /// A boolean.
    pub fn boolean(&self, key: &str) -> Result<bool, ConfigError> {
        let v = self.lookup(key).ok_or_else(|| self.missing(key))?;
        match v.get_ref() {
            DeValue::Boolean(b) => Ok(*b),
            other => Err(self.wrong_type(key, &v.span(), "true or false", other)),
        }
    }

    /// A bare number (integer or float).
    pub fn number(&self, key: &str) -> Result<f64, ConfigError> {
        let v = self.lookup(key).ok_or_else(|| self.missing(key))?;
        let parsed = match v.get_ref() {
            DeValue::Float(f) => f.as_str().replace('_', "").parse::<f64>().ok(),
            DeValue::Integer(i) => i64::from_str_radix(&i.as_str().replace('_', ""), i.radix()).ok().map(|n| n as f64),
            other => return Err(self.wrong_type(key, &v.span(), "a number", other)),
        };
        parsed.ok_or_else(|| self.non_physical(key, &v.span(), "?", "", "not a representable number"))
    }

    /// A bare number that must pass `check` (`unit` is only for the message).
    pub fn checked(&self, key: &str, unit: &str, check: Check) -> Result<f64, ConfigError> {
        let x = self.number(key)?;
        match check.violation(x) {
            Some(why) => {
                let span = self.lookup(key).map(|v| v.span()).unwrap_or_else(|| self.span.clone());
                Err(self.non_physical(key, &span, &x.to_string(), unit, &why))
            }
            None => Ok(x),
        }
    }

    /// An array of tables (`[[key]]`), each a section named `key[i]`.
    pub fn tables(&self, key: &str) -> Result<Vec<Section<'d, 'a>>, ConfigError> {
        let v = self.lookup(key).ok_or_else(|| self.missing(key))?;
        let DeValue::Array(items) = v.get_ref() else {
            return Err(self.wrong_type(key, &v.span(), "an array of tables", v.get_ref()));
        };
        items
            .iter()
            .enumerate()
            .map(|(i, item)| match item.get_ref() {
                DeValue::Table(t) => Ok(Section {
                    doc: self.doc,
                    prefix: format!("{}[{}]", self.path(key), i + 1),
                    table: t,
                    span: item.span(),
                    used: RefCell::new(BTreeSet::new()),
                }),
                other => Err(self.wrong_type(key, &item.span(), "a table", other)),
            })
            .collect()
    }

    /// The line this section starts on.
    pub fn line(&self) -> usize {
        self.doc.line(&self.span)
    }

    /// Fails on the first key of this table that was never read.
    pub fn finish(&self) -> Result<(), ConfigError> {
        let used = self.used.borrow();
        for (k, _) in self.table.iter() {
            if !used.contains(k.get_ref().as_ref()) {
                return Err(ConfigError::Unknown {
                    file: self.doc.file.clone(),
                    line: self.doc.line(&k.span()),
                    key: self.path(k.get_ref()),
                });
            }
        }
        Ok(())
    }
}

fn type_name(v: &DeValue) -> &'static str {
    match v {
        DeValue::String(_) => "a string",
        DeValue::Integer(_) => "an integer",
        DeValue::Float(_) => "a float",
        DeValue::Boolean(_) => "a boolean",
        DeValue::Datetime(_) => "a datetime",
        DeValue::Array(_) => "an array",
        DeValue::Table(_) => "a table",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SRC: &str = "[masses]\nm_s = { value = 85, unit = \"kg\", source = \"Table 2\" }\nm_c = { value = -1, unit = \"kg\", source = \"x\" }\nm_g = { value = 1, unit = \"g\", source = \"x\" }\nm_t = \"heavy\"\n";

    #[test]
    fn reads_a_quantity() {
        let doc = TomlDoc::parse("t.toml", SRC).unwrap();
        let m = doc.root().table("masses").unwrap();
        assert_eq!(m.quantity("m_s", "kg", Check::Positive).unwrap(), 85.0);
    }

    #[test]
    fn errors_name_file_line_and_key() {
        let doc = TomlDoc::parse("t.toml", SRC).unwrap();
        let m = doc.root().table("masses").unwrap();
        let e = m.quantity("m_c", "kg", Check::Positive).unwrap_err().to_string();
        assert!(e.starts_with("t.toml:3: `masses.m_c`"), "{e}");
        assert!(e.contains("must be positive"), "{e}");
        let e = m.quantity("m_g", "kg", Check::Positive).unwrap_err().to_string();
        assert!(e.starts_with("t.toml:4: `masses.m_g`") && e.contains("\"g\""), "{e}");
        let e = m.quantity("m_t", "kg", Check::Positive).unwrap_err().to_string();
        assert!(e.starts_with("t.toml:5: `masses.m_t`") && e.contains("a string"), "{e}");
        let e = m.quantity("m_x", "kg", Check::Positive).unwrap_err().to_string();
        assert!(e.contains("missing key `masses.m_x`"), "{e}");
    }

    #[test]
    fn unread_keys_are_unknown() {
        let doc = TomlDoc::parse("t.toml", SRC).unwrap();
        let m = doc.root().table("masses").unwrap();
        m.quantity("m_s", "kg", Check::Positive).unwrap();
        let e = m.finish().unwrap_err().to_string();
        assert!(e.contains("unknown key `masses.m_c`") && e.starts_with("t.toml:3"), "{e}");
    }

    #[test]
    fn syntax_errors_carry_a_line() {
        let e = TomlDoc::parse("bad.toml", "a = 1\nb = = 2\n").err().unwrap().to_string();
        assert!(e.starts_with("bad.toml:2"), "{e}");
    }
}
