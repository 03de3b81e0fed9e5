//! Numeric values of a TOML file addressed by dotted paths, read and
//! rewritten in place with `toml_edit`, so that comments, units, sources
//! and layout survive (a calibrated rig file is the original with a few
//! numbers changed).
//!
//! A path names either a quantity table `{ value = …, unit = …, source = … }`
//! (its `value` is read or written) or a plain floating-point key. Integer
//! keys (counts) are not quantities and are refused. This module only
//! interprets text it is given; it never opens files.

use toml_edit::{DocumentMut, Item, Value};

/// Why a path could not be read or written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EditError {
    #[error("TOML syntax: {0}")]
    Syntax(String),
    #[error("no key `{path}` (at `{at}` the keys are: {choices})")]
    Unknown { path: String, at: String, choices: String },
    #[error("`{path}` is {found}, not a number or a {{ value, unit, source }} quantity")]
    NotANumber { path: String, found: String },
    #[error("`{path}` is an integer count, not a real-valued quantity")]
    Integer { path: String },
    #[error("`{path}`: {value} is not finite")]
    NotFinite { path: String, value: f64 },
}

/// A TOML document open for numeric edits.
#[derive(Debug, Clone)]
pub struct NumericDoc {
    doc: DocumentMut,
}

fn kind(item: &Item) -> &'static str {
    match item {
        Item::None => "nothing",
        Item::Table(_) | Item::Value(Value::InlineTable(_)) => "a table",
        Item::ArrayOfTables(_) | Item::Value(Value::Array(_)) => "an array",
        Item::Value(Value::String(_)) => "a string",
        Item::Value(Value::Boolean(_)) => "a boolean",
        Item::Value(Value::Datetime(_)) => "a date",
        Item::Value(Value::Integer(_)) => "an integer",
        Item::Value(Value::Float(_)) => "a float",
    }
}

impl NumericDoc {
    pub fn parse(text: &str) -> Result<Self, EditError> {
        text.parse::<DocumentMut>().map(|doc| Self { doc }).map_err(|e| EditError::Syntax(e.to_string()))
    }

    /// The item at `path`, or the error naming the first missing segment.
    fn item(&self, path: &str) -> Result<&Item, EditError> {
        let mut item = self.doc.as_item();
        let mut at = String::new();
        for seg in path.split('.') {
            let next = item.as_table_like().and_then(|t| t.get(seg));
            let Some(next) = next else {
                let choices = item
                    .as_table_like()
                    .map(|t| t.iter().map(|(k, _)| k.to_string()).collect::<Vec<_>>().join(", "))
                    .unwrap_or_else(|| {
                        format!("none ({} holds {})", if at.is_empty() { "the file" } else { &at }, kind(item))
                    });
                return Err(EditError::Unknown {
                    path: path.into(),
                    at: if at.is_empty() { "top level".into() } else { at },
                    choices,
                });
            };
            item = next;
            at = if at.is_empty() { seg.to_string() } else { format!("{at}.{seg}") };
        }
        Ok(item)
    }

    /// Where the number of `path` lives: the item itself or its `value`.
    fn number_key(&self, path: &str) -> Result<Option<&'static str>, EditError> {
        let item = self.item(path)?;
        let (leaf, key) = match item.as_table_like().and_then(|t| t.get("value")) {
            Some(v) => (v, Some("value")),
            None => (item, None),
        };
        match leaf {
            Item::Value(Value::Float(_)) => Ok(key),
            Item::Value(Value::Integer(_)) if key.is_some() => Ok(key),
            Item::Value(Value::Integer(_)) => Err(EditError::Integer { path: path.into() }),
            other => Err(EditError::NotANumber { path: path.into(), found: kind(other).into() }),
        }
    }

    /// The number at `path`.
    pub fn get(&self, path: &str) -> Result<f64, EditError> {
        let key = self.number_key(path)?;
        let item = self.item(path)?;
        let leaf = match key {
            Some(k) => item.as_table_like().and_then(|t| t.get(k)),
            None => Some(item),
        };
        match leaf.and_then(Item::as_value) {
            Some(Value::Float(f)) => Ok(*f.value()),
            Some(Value::Integer(i)) => Ok(*i.value() as f64),
            _ => Err(EditError::NotANumber { path: path.into(), found: "nothing".into() }),
        }
    }

    /// Writes `value` at `path` as a float, keeping the old value's
    /// surrounding whitespace and comments.
    pub fn set(&mut self, path: &str, value: f64) -> Result<(), EditError> {
        if !value.is_finite() {
            return Err(EditError::NotFinite { path: path.into(), value });
        }
        let key = self.number_key(path)?;
        let mut item = self.doc.as_item_mut();
        for seg in path.split('.').chain(key) {
            item = match item.as_table_like_mut().and_then(|t| t.get_mut(seg)) {
                Some(i) => i,
                None => return Err(EditError::NotANumber { path: path.into(), found: "nothing".into() }),
            };
        }
        if let Some(v) = item.as_value_mut() {
            let decor = v.decor().clone();
            *v = Value::from(value);
            *v.decor_mut() = decor;
        }
        Ok(())
    }

    /// Every path [`NumericDoc::set`] accepts, in file order.
    pub fn numeric_paths(&self) -> Vec<String> {
        let mut out = Vec::new();
        walk(self.doc.as_item(), "", &mut out);
        out.into_iter().filter(|p| self.number_key(p).is_ok()).collect()
    }
}

fn walk(item: &Item, prefix: &str, out: &mut Vec<String>) {
    let Some(t) = item.as_table_like() else {
        if !prefix.is_empty() {
            out.push(prefix.to_string());
        }
        return;
    };
    if t.get("value").is_some() && !prefix.is_empty() {
        out.push(prefix.to_string());
        return;
    }
    for (k, v) in t.iter() {
        let p = if prefix.is_empty() { k.to_string() } else { format!("{prefix}.{k}") };
        walk(v, &p, out);
    }
}

impl std::fmt::Display for NumericDoc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.doc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "# a rig\n[seat]\nk_s = { value = 1.2e4, unit = \"N/m\", source = \"paper\" } # stiff\nc_s = { value = 218, unit = \"N*s/m\", source = \"paper\" }\n[scenario]\nsubsteps = 4\nname = \"x\"\nratio = 0.5\n";

    #[test]
    fn a_quantity_is_set_in_place_and_the_rest_is_kept() {
        let mut d = NumericDoc::parse(TEXT).unwrap();
        assert_eq!(d.get("seat.c_s").unwrap(), 218.0);
        d.set("seat.c_s", 1234.5).unwrap();
        d.set("scenario.ratio", 0.25).unwrap();
        let out = d.to_string();
        assert!(out.contains("c_s = { value = 1234.5, unit = \"N*s/m\", source = \"paper\" }"), "{out}");
        assert!(out.contains("ratio = 0.25\n") && out.contains("# stiff") && out.starts_with("# a rig"), "{out}");
        assert_eq!(NumericDoc::parse(&out).unwrap().get("seat.c_s").unwrap(), 1234.5);
    }

    #[test]
    fn a_value_round_trips_bit_for_bit() {
        let mut d = NumericDoc::parse(TEXT).unwrap();
        let x = 0.1 + 0.2;
        d.set("seat.k_s", x).unwrap();
        assert_eq!(NumericDoc::parse(&d.to_string()).unwrap().get("seat.k_s").unwrap().to_bits(), x.to_bits());
    }

    #[test]
    fn bad_paths_are_refused_with_what_is_there() {
        let d = NumericDoc::parse(TEXT).unwrap();
        let e = d.get("seat.k_z").unwrap_err().to_string();
        assert!(e.contains("seat.k_z") && e.contains("k_s, c_s"), "{e}");
        assert!(matches!(d.get("scenario.name"), Err(EditError::NotANumber { .. })));
        assert!(matches!(d.get("scenario.substeps"), Err(EditError::Integer { .. })));
        assert!(matches!(d.get("seat"), Err(EditError::NotANumber { .. })));
        let e = d.get("scenario.ratio.more").unwrap_err().to_string();
        assert!(e.contains("a float"), "{e}");
        let mut d = d;
        assert!(matches!(d.set("seat.k_s", f64::NAN), Err(EditError::NotFinite { .. })));
    }

    #[test]
    fn numeric_paths_list_quantities_and_floats_only() {
        let d = NumericDoc::parse(TEXT).unwrap();
        assert_eq!(d.numeric_paths(), ["seat.k_s", "seat.c_s", "scenario.ratio"]);
    }
}
