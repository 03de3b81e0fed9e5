//! A uniformly sampled multi-channel record (`t_s` plus named columns), as
//! written by `simulate` or by any tool that names its CSV columns.
//!
//! Parsing is pure (text in); every error names the file and line. Nothing
//! is dropped silently: a bad row stops the load with its line number.

/// Why a record could not be loaded.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RecordError {
    #[error("{file}:1: {message}")]
    Header { file: String, message: String },
    #[error("{file}:{line}: {message}")]
    Row { file: String, line: usize, message: String },
    #[error("{file}: {message}")]
    Record { file: String, message: String },
}

/// Named columns on a uniform time base.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Where it came from, for messages.
    pub origin: String,
    pub fs_hz: f64,
    pub t_s: Vec<f64>,
    pub columns: Vec<(String, Vec<f64>)>,
}

impl Record {
    /// Parses CSV with a header row; one column must be `t_s`, strictly
    /// increasing on a uniform grid.
    pub fn from_csv(file: &str, text: &str) -> Result<Self, RecordError> {
        let mut lines = text.lines().enumerate();
        let header = lines.next().map(|(_, l)| l).unwrap_or("");
        let names: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
        let herr = |message: String| RecordError::Header { file: file.into(), message };
        if header.trim().is_empty() {
            return Err(herr("empty file: expected a header row naming the columns".into()));
        }
        for (i, n) in names.iter().enumerate() {
            if n.is_empty() {
                return Err(herr(format!("column {} has no name", i + 1)));
            }
            if let Some(j) = names[..i].iter().position(|m| m == n) {
                return Err(herr(format!("duplicate column `{n}` (columns {} and {})", j + 1, i + 1)));
            }
        }
        let t_col = names.iter().position(|n| n == "t_s").ok_or_else(|| herr("missing column `t_s`".into()))?;
        let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
        let mut line_of_row = Vec::new();
        for (ln, line) in lines {
            let line_no = ln + 1;
            if line.trim().is_empty() {
                continue;
            }
            line_of_row.push(line_no);
            let rerr = |message: String| RecordError::Row { file: file.into(), line: line_no, message };
            let mut count = 0;
            for (k, field) in line.split(',').enumerate() {
                if k >= names.len() {
                    count = k + 1;
                    continue;
                }
                let f = field.trim();
                let v: f64 = f.parse().map_err(|_| rerr(format!("column `{}`: `{f}` is not a number", names[k])))?;
                if !v.is_finite() {
                    return Err(rerr(format!("column `{}`: `{f}` is not finite", names[k])));
                }
                cols[k].push(v);
                count = k + 1;
            }
            if count != names.len() {
                return Err(rerr(format!("{count} fields, header has {}", names.len())));
            }
        }
        let t = std::mem::take(&mut cols[t_col]);
        if t.len() < 2 {
            return Err(RecordError::Record {
                file: file.into(),
                message: format!("{} data rows; need at least 2", t.len()),
            });
        }
        let dt = t[1] - t[0];
        if !(dt > 0.0) {
            return Err(RecordError::Row {
                file: file.into(),
                line: line_of_row[1],
                message: format!("t_s does not increase ({} then {})", t[0], t[1]),
            });
        }
        for k in 1..t.len() {
            let step = t[k] - t[k - 1];
            if step <= 0.0 {
                return Err(RecordError::Row {
                    file: file.into(),
                    line: line_of_row[k],
                    message: format!("t_s is not increasing ({} after {})", t[k], t[k - 1]),
                });
            }
            if (step - dt).abs() > 1e-6 * dt.max(1e-6) + 1e-9 {
                return Err(RecordError::Row {
                    file: file.into(),
                    line: line_of_row[k],
                    message: format!("t_s is not uniform: step {step} s, expected {dt} s"),
                });
            }
        }
        // The sample period from the whole span, so rounding in t_s does not bias fs.
        let fs_hz = (t.len() - 1) as f64 / (t[t.len() - 1] - t[0]);
        let columns = names.into_iter().zip(cols).enumerate().filter(|(i, _)| *i != t_col).map(|(_, c)| c).collect();
        Ok(Record { origin: file.to_string(), fs_hz, t_s: t, columns })
    }

    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.columns.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_slice())
    }

    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Index range of the half-open window `skip ≤ t < skip + duration`
    /// (to the end when `duration` is `None`).
    pub fn window(&self, skip_s: f64, duration_s: Option<f64>) -> std::ops::Range<usize> {
        let t0 = self.t_s[0] + skip_s;
        let start = self.t_s.partition_point(|&t| t < t0 - 1e-9);
        let end = match duration_s {
            Some(d) => self.t_s.partition_point(|&t| t < t0 + d - 1e-9),
            None => self.t_s.len(),
        };
        start..end.max(start)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_windows() {
        let csv = "t_s,a,b\n0.0,1,2\n0.5,3,4\n1.0,5,6\n1.5,7,8\n";
        let r = Record::from_csv("r.csv", csv).unwrap();
        assert_eq!(r.fs_hz, 2.0);
        assert_eq!(r.column("b").unwrap(), &[2.0, 4.0, 6.0, 8.0]);
        assert_eq!(r.window(0.5, Some(1.0)), 1..3);
        assert_eq!(r.window(0.5, None), 1..4);
    }

    #[test]
    fn errors_name_file_and_line() {
        let cases = [
            ("t_s,a,a\n0,1,2\n", "r.csv:1: duplicate column `a`"),
            ("x,a\n0,1\n", "r.csv:1: missing column `t_s`"),
            ("t_s,a\n0,1\n1,NaN\n", "r.csv:3: column `a`: `NaN` is not finite"),
            ("t_s,a\n0,1\n1,x\n", "r.csv:3: column `a`: `x` is not a number"),
            ("t_s,a\n0,1\n1\n", "r.csv:3: 1 fields, header has 2"),
            ("t_s,a\n0,1\n1,1\n3,1\n", "r.csv:4: t_s is not uniform"),
            ("t_s,a\n0,1\n1,1\n0.5,1\n", "r.csv:4: t_s is not increasing"),
            ("t_s,a\n0,1\n", "r.csv: 1 data rows"),
        ];
        for (text, want) in cases {
            let e = Record::from_csv("r.csv", text).unwrap_err().to_string();
            assert!(e.starts_with(want), "{e} (wanted {want})");
        }
    }
}
