//! ASAM OpenCRG road files: a road's long sections read into the two wheel
//! tracks of a [`Terrain`], and a terrain written back as an OpenCRG file.
//!
//! Read: the text header (`$CT`, `$ROAD_CRG`, `$KD_DEFINITION`; keys in any
//! case), then the data after the `$$$$` separator in any of the four
//! formats: `KRBI` / `KDBI` (big-endian `f32` / `f64`, 20 / 10 values per
//! 80-byte record, records filled in turn, the last padded with NaN) and
//! `LRFI` / `LDFI` (10 / 20 characters per value, 8 / 4 per line, each row
//! on a new line; a field starting with `*` is missing). Long-section
//! positions come from `LONG_SECTION_V_RIGHT/LEFT/INCREMENT` or from
//! channels named `long section at v = …`. The reference line's heading,
//! curvature, slope and banking are ignored, with a warning when present.
//!
//! Pure: bytes in, a terrain and warnings out; the caller reads the file.
//! Not supported (refused or warned): `$ROAD_CRG_FILE` references
//! (refused), options and modifiers (ignored with a warning).

use std::path::Path;

use crate::model::Terrain;
use crate::model::terrain::TerrainError;

/// Why a CRG file was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CrgError {
    #[error("{file}:{line}: {message}")]
    At { file: String, line: usize, message: String },
    #[error("{file}: {message}")]
    Data { file: String, message: String },
}

/// Why a terrain file could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum TerrainFileError {
    #[error("{file}: cannot read: {source}")]
    Io { file: String, source: std::io::Error },
    #[error(transparent)]
    Csv(#[from] TerrainError),
    #[error(transparent)]
    Crg(#[from] CrgError),
}

/// Lateral positions of the right (side 1, `y = −b6`) and left (side 2,
/// `y = +b7`) wheel tracks, m: where a road's long sections are read.
pub fn track_y_m(p: &crate::model::Params) -> [f64; 2] {
    [-p.lengths.b6_m, p.lengths.b7_m]
}

/// Whether `path` names an OpenCRG file (by its `.crg` extension).
pub fn is_crg(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("crg"))
}

/// A measured terrain file: OpenCRG (`.crg`, its tracks read at the wheel
/// tracks' lateral positions `track_y_m` = [right, left], m, v positive
/// left) or the `s_m,left_m,right_m` CSV. Returns the warnings too.
pub fn load_terrain(path: &Path, track_y_m: [f64; 2]) -> Result<(Terrain, Vec<String>), TerrainFileError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| TerrainFileError::Io { file: file.clone(), source })?;
    if is_crg(path) {
        let road = parse(&file, &bytes)?;
        let t = road.terrain(&file, track_y_m[0], track_y_m[1])?;
        return Ok((t, road.warnings));
    }
    let text = String::from_utf8(bytes).map_err(|e| TerrainFileError::Io {
        file: file.clone(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, format!("not UTF-8 text ({e}); a .crg file?")),
    })?;
    Ok((Terrain::from_csv(&file, &text)?, Vec::new()))
}

/// The data formats of OpenCRG.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Krbi,
    Kdbi,
    Lrfi,
    Ldfi,
}

/// A parsed road: long sections on a uniform `u` grid.
#[derive(Debug, Clone, PartialEq)]
pub struct CrgRoad {
    pub u0_m: f64,
    pub du_m: f64,
    /// Lateral position of each long section, m (positive left), increasing.
    pub v_m: Vec<f64>,
    /// Elevation `[row][section]`, m; NaN where missing.
    pub z_m: Vec<Vec<f64>>,
    pub format: Format,
    /// What was present but ignored.
    pub warnings: Vec<String>,
}

/// One `D:` channel and the line that defined it.
struct Channel {
    name: String,
    line: usize,
}

/// Everything the header says.
#[derive(Default)]
struct Header {
    keys: Vec<(String, f64, usize)>,
    format: Option<(String, usize)>,
    u_def: Option<(f64, f64)>,
    channels: Vec<Channel>,
    road_line: usize,
    kd_line: usize,
    warnings: Vec<String>,
}

impl Header {
    fn key(&self, k: &str) -> Option<(f64, usize)> {
        self.keys.iter().find(|(n, _, _)| n == k).map(|(_, v, l)| (*v, *l))
    }
}

fn at(file: &str, line: usize, message: impl Into<String>) -> CrgError {
    CrgError::At { file: file.into(), line, message: message.into() }
}

fn latin1(b: &[u8]) -> String {
    b.iter().map(|&c| c as char).collect()
}

/// A numeric value as OpenCRG writes it (Fortran `D` exponents included).
fn number(s: &str) -> Option<f64> {
    s.trim().replace(['D', 'd'], "E").parse::<f64>().ok()
}

/// Parses a CRG file's bytes.
pub fn parse(file: &str, bytes: &[u8]) -> Result<CrgRoad, CrgError> {
    let (header, data, data_line) = split_header(file, bytes)?;
    let format = match header.format.as_ref().map(|(f, l)| (f.to_ascii_uppercase(), *l)) {
        None => Format::Krbi,
        Some((f, l)) => match f.as_str() {
            "KRBI" => Format::Krbi,
            "KDBI" => Format::Kdbi,
            "LRFI" => Format::Lrfi,
            "LDFI" => Format::Ldfi,
            _ => return Err(at(file, l, format!("data format `{f}` is not one of KRBI, KDBI, LRFI, LDFI"))),
        },
    };
    if header.channels.is_empty() {
        return Err(at(file, header.kd_line.max(1), "no data channels (`D:` lines in $KD_DEFINITION)"));
    }
    let (u0_m, du_m) = u_grid(file, &header)?;
    let nc = header.channels.len();
    let rows = match format {
        Format::Krbi | Format::Kdbi => binary_rows(file, data, nc, format, expected_rows(&header, u0_m, du_m))?,
        Format::Lrfi | Format::Ldfi => text_rows(file, data, data_line, nc, format)?,
    };
    if let Some(n) = expected_rows(&header, u0_m, du_m)
        && n != rows.len()
    {
        return Err(CrgError::Data {
            file: file.into(),
            message: format!("{} data rows, but REFERENCE_LINE_START_U .. END_U / INCREMENT gives {n}", rows.len()),
        });
    }
    let (sections, v_m) = long_sections(file, &header)?;
    let mut warnings = header.warnings;
    reference_line_warnings(&header.channels, &rows, &header.keys, &mut warnings);
    let z_m = rows.iter().map(|r| sections.iter().map(|&c| r[c]).collect()).collect();
    Ok(CrgRoad { u0_m, du_m, v_m, z_m, format, warnings })
}

/// The header up to the separator, the data bytes after it and the data's
/// first line number.
fn split_header<'a>(file: &str, bytes: &'a [u8]) -> Result<(Header, &'a [u8], usize), CrgError> {
    let mut h = Header::default();
    let mut block = String::new();
    let mut pos = 0;
    let mut line_no = 0;
    while pos < bytes.len() {
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map_or(bytes.len(), |k| pos + k);
        let line = latin1(&bytes[pos..end]);
        let line = line.trim_end_matches('\r');
        line_no += 1;
        pos = (end + 1).min(bytes.len());
        if line.starts_with("$$$$") {
            return Ok((h, &bytes[pos..], line_no + 1));
        }
        if let Some(rest) = line.strip_prefix('$') {
            let name: String = rest.chars().take_while(|c| !c.is_whitespace() && *c != '!').collect();
            block = name.to_ascii_uppercase();
            match block.as_str() {
                "ROAD_CRG" => h.road_line = line_no,
                "KD_DEFINITION" => h.kd_line = line_no,
                "ROAD_CRG_FILE" => return Err(at(file, line_no, "$ROAD_CRG_FILE references are not supported")),
                "ROAD_CRG_OPTS" | "ROAD_CRG_MODS" | "ROAD_CRG_MPRO" => {
                    h.warnings.push(format!(
                        "{file}:{line_no}: ${block} ignored (options, modifiers and map projections are not applied)"
                    ));
                }
                _ => {}
            }
            continue;
        }
        if line.starts_with('*') {
            continue;
        }
        let content = line.split('!').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        match block.as_str() {
            "ROAD_CRG" => road_key(file, line_no, content, &mut h)?,
            "KD_DEFINITION" => kd_line(file, line_no, content, &mut h)?,
            _ => {}
        }
    }
    Err(at(file, line_no.max(1), "no `$$$$` separator line: the header never ends"))
}

fn road_key(file: &str, line: usize, content: &str, h: &mut Header) -> Result<(), CrgError> {
    let Some((k, v)) = content.split_once('=') else {
        return Err(at(file, line, format!("expected `KEY = value` in $ROAD_CRG, found `{content}`")));
    };
    let key = k.trim().to_ascii_uppercase();
    let value = number(v).ok_or_else(|| at(file, line, format!("{key}: `{}` is not a number", v.trim())))?;
    h.keys.push((key, value, line));
    Ok(())
}

fn kd_line(file: &str, line: usize, content: &str, h: &mut Header) -> Result<(), CrgError> {
    if let Some(f) = content.strip_prefix("#:") {
        h.format = Some((f.trim().to_string(), line));
    } else if let Some(d) = content.strip_prefix("D:") {
        h.channels.push(Channel { name: d.split(',').next().unwrap_or("").trim().to_ascii_lowercase(), line });
    } else if let Some(u) = content.strip_prefix("U:") {
        let f: Vec<&str> = u.split(',').map(str::trim).collect();
        if let [_, _, start, inc, ..] = f.as_slice() {
            let (Some(s), Some(i)) = (number(start), number(inc)) else {
                return Err(at(file, line, format!("`U:{u}`: start and increment must be numbers")));
            };
            h.u_def = Some((s, i));
        }
    }
    Ok(())
}

fn u_grid(file: &str, h: &Header) -> Result<(f64, f64), CrgError> {
    let inc = h.key("REFERENCE_LINE_INCREMENT").map(|(v, _)| v).or(h.u_def.map(|(_, i)| i));
    let Some(du) = inc else {
        return Err(at(
            file,
            h.road_line.max(1),
            "missing REFERENCE_LINE_INCREMENT in $ROAD_CRG (and no `U:reference line u,m,start,increment`)",
        ));
    };
    if !(du > 0.0 && du.is_finite()) {
        let line = h.key("REFERENCE_LINE_INCREMENT").map_or(h.kd_line, |(_, l)| l);
        return Err(at(file, line, format!("REFERENCE_LINE_INCREMENT = {du}: must be positive")));
    }
    let u0 = h.key("REFERENCE_LINE_START_U").map(|(v, _)| v).or(h.u_def.map(|(s, _)| s)).unwrap_or(0.0);
    Ok((u0, du))
}

fn expected_rows(h: &Header, u0: f64, du: f64) -> Option<usize> {
    let (end, _) = h.key("REFERENCE_LINE_END_U")?;
    let n = (end - u0) / du;
    (n >= 0.0 && n.is_finite()).then(|| n.round() as usize + 1)
}

/// Which channels are long sections, and their `v`, increasing.
fn long_sections(file: &str, h: &Header) -> Result<(Vec<usize>, Vec<f64>), CrgError> {
    let idx: Vec<usize> = (0..h.channels.len()).filter(|&k| h.channels[k].name.starts_with("long section")).collect();
    if idx.is_empty() {
        return Err(at(file, h.kd_line.max(1), "no `long section` channels"));
    }
    let explicit: Vec<Option<f64>> = idx
        .iter()
        .map(|&k| {
            h.channels[k]
                .name
                .split_once("at v =")
                .and_then(|(_, v)| number(v.trim_end_matches(|c: char| c.is_alphabetic())))
        })
        .collect();
    let v: Vec<f64> = if explicit.iter().all(Option::is_some) {
        explicit.into_iter().flatten().collect()
    } else {
        declared_v(file, h, idx.len())?
    };
    for (w, k) in v.windows(2).zip(&idx[1..]) {
        if !(w[1] > w[0]) {
            return Err(at(
                file,
                h.channels[*k].line,
                format!("long sections must run right to left with increasing v: {} after {}", w[1], w[0]),
            ));
        }
    }
    Ok((idx, v))
}

/// The uniform `v` grid of the header. OpenCRG's defaults: with only
/// the increment the sections are centred on the reference line, with one
/// edge the other follows from the channel count.
fn declared_v(file: &str, h: &Header, n: usize) -> Result<Vec<f64>, CrgError> {
    let get = |k: &str| h.key(k).map(|(v, _)| v);
    let Some((inc, line)) = h.key("LONG_SECTION_V_INCREMENT") else {
        return Err(at(
            file,
            h.road_line.max(1),
            "missing LONG_SECTION_V_INCREMENT in $ROAD_CRG (and the channels give no `at v =`)",
        ));
    };
    let span = (n as f64 - 1.0) * inc;
    let (right, left) = match (get("LONG_SECTION_V_RIGHT"), get("LONG_SECTION_V_LEFT")) {
        (Some(r), Some(l)) => (r, l),
        (Some(r), None) => (r, r + span),
        (None, Some(l)) => (l - span, l),
        (None, None) => (-span / 2.0, span / 2.0),
    };
    let steps = (left - right) / inc;
    if !(inc > 0.0) || (steps - steps.round()).abs() > 1e-6 || steps.round() as usize + 1 != n {
        return Err(at(
            file,
            line,
            format!(
                "non-uniform v: {right} .. {left} m in steps of {inc} m is not a uniform grid of the file's {n} long sections"
            ),
        ));
    }
    Ok((0..n).map(|k| right + k as f64 * inc).collect())
}

fn binary_rows(file: &str, data: &[u8], nc: usize, f: Format, rows: Option<usize>) -> Result<Vec<Vec<f64>>, CrgError> {
    let size = if f == Format::Krbi { 4 } else { 8 };
    if !data.len().is_multiple_of(80) {
        return Err(CrgError::Data {
            file: file.into(),
            message: format!("binary data of {} bytes is not a whole number of 80-byte records", data.len()),
        });
    }
    let values: Vec<f64> = data
        .chunks_exact(size)
        .map(|c| match c.try_into() {
            Ok(b4) if size == 4 => f64::from(f32::from_be_bytes(b4)),
            _ => c.try_into().map(f64::from_be_bytes).unwrap_or(f64::NAN),
        })
        .collect();
    let mut n = rows.unwrap_or(values.len() / nc);
    if values.len() < n * nc {
        return Err(CrgError::Data {
            file: file.into(),
            message: format!("binary data holds {} values, {n} rows of {nc} channels need {}", values.len(), n * nc),
        });
    }
    if rows.is_none() {
        // Without END_U the last record's NaN padding may look like rows.
        while n > 0
            && values[(n - 1) * nc..n * nc].iter().all(|v| v.is_nan())
            && (values.len() - (n - 1) * nc) * size <= 80
        {
            n -= 1;
        }
    }
    if let Some(k) = values[n * nc..].iter().position(|v| !v.is_nan()) {
        return Err(CrgError::Data {
            file: file.into(),
            message: format!("value {} after the last row is not NaN padding", n * nc + k),
        });
    }
    Ok(values[..n * nc].chunks(nc).map(<[f64]>::to_vec).collect())
}

fn text_rows(file: &str, data: &[u8], first_line: usize, nc: usize, f: Format) -> Result<Vec<Vec<f64>>, CrgError> {
    let width = if f == Format::Lrfi { 10 } else { 20 };
    let per_line = 80 / width;
    let text = latin1(data);
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .map(|(k, l)| (first_line + k, l.trim_end_matches('\r').trim_end()))
        .filter(|(_, l)| !l.is_empty())
        .collect();
    let lines_per_row = nc.div_ceil(per_line);
    if !lines.len().is_multiple_of(lines_per_row) {
        let (ln, _) = lines[lines.len() - lines.len() % lines_per_row];
        return Err(at(
            file,
            ln,
            format!("ragged data: the last row is incomplete ({nc} values take {lines_per_row} line(s))"),
        ));
    }
    let mut rows = Vec::with_capacity(lines.len() / lines_per_row);
    for chunk in lines.chunks(lines_per_row) {
        let mut row = Vec::with_capacity(nc);
        for (k, (ln, l)) in chunk.iter().enumerate() {
            let fields = (nc - k * per_line).min(per_line);
            // Columns are byte positions: a Latin-1 letter (two bytes here)
            // would shift them, and slicing inside it panicked (fuzz: crg).
            if !l.is_ascii() {
                return Err(at(file, *ln, "a data row holds a non-ASCII character"));
            }
            if l.len() != fields * width {
                return Err(at(
                    file,
                    *ln,
                    format!("ragged row: {} characters, expected {fields} values of {width}", l.chars().count()),
                ));
            }
            for j in 0..fields {
                let s = &l[j * width..(j + 1) * width];
                let v = if s.trim_start().starts_with('*') {
                    f64::NAN
                } else {
                    number(s)
                        .ok_or_else(|| at(file, *ln, format!("value {}: `{}` is not a number", j + 1, s.trim())))?
                };
                row.push(v);
            }
        }
        rows.push(row);
    }
    Ok(rows)
}

/// Heading, curvature, slope and banking are not modelled: warn when a
/// file has them (channels with any non-zero value, or header keys).
fn reference_line_warnings(ch: &[Channel], rows: &[Vec<f64>], keys: &[(String, f64, usize)], out: &mut Vec<String>) {
    for (k, c) in ch.iter().enumerate() {
        if c.name.starts_with("long section") {
            continue;
        }
        let used = rows.iter().any(|r| r[k].is_finite() && r[k] != 0.0);
        if used {
            out.push(format!("channel `{}` (line {}) ignored: the model reads the long sections only", c.name, c.line));
        }
    }
    let curved = |a: &str, b: &str| {
        let g = |n: &str| keys.iter().find(|(k, _, _)| k == n).map(|(_, v, _)| *v);
        g(a).unwrap_or(0.0) != 0.0 || g(b).unwrap_or(0.0) != 0.0
    };
    for (what, a, b) in [
        ("heading", "REFERENCE_LINE_START_PHI", "REFERENCE_LINE_END_PHI"),
        ("slope", "REFERENCE_LINE_START_S", "REFERENCE_LINE_END_S"),
        ("banking", "REFERENCE_LINE_START_B", "REFERENCE_LINE_END_B"),
    ] {
        if curved(a, b) {
            out.push(format!(
                "reference line {what} ({a}, {b}) ignored: the tracks are read along u as a straight road"
            ));
        }
    }
}

impl CrgRoad {
    /// The two wheel tracks at lateral positions `v_right_m` (track 1) and
    /// `v_left_m` (track 2), interpolated linearly in `v`; a missing value
    /// a track needs is refused with its position.
    pub fn terrain(&self, origin: &str, v_right_m: f64, v_left_m: f64) -> Result<Terrain, CrgError> {
        let right = self.track(origin, v_right_m, "right")?;
        let left = self.track(origin, v_left_m, "left")?;
        Terrain::from_tracks(origin, self.u0_m, self.du_m, &right, &left)
            .map_err(|e| CrgError::Data { file: origin.into(), message: e.to_string() })
    }

    fn track(&self, origin: &str, v: f64, side: &str) -> Result<Vec<f64>, CrgError> {
        let (lo, hi) = (self.v_m[0], self.v_m[self.v_m.len() - 1]);
        if !(v >= lo - 1e-9 && v <= hi + 1e-9) {
            return Err(CrgError::Data {
                file: origin.into(),
                message: format!("the {side} track at v = {v} m lies outside the long sections (v = {lo} .. {hi} m)"),
            });
        }
        let j = self.v_m.partition_point(|x| *x <= v).clamp(1, self.v_m.len().max(2) - 1);
        let (a, b) = if self.v_m.len() == 1 { (0, 0) } else { (j - 1, j) };
        let w = if a == b { 0.0 } else { ((v - self.v_m[a]) / (self.v_m[b] - self.v_m[a])).clamp(0.0, 1.0) };
        let mut out = Vec::with_capacity(self.z_m.len());
        for (r, row) in self.z_m.iter().enumerate() {
            let (za, zb) = (row[a], row[b]);
            let z = if w == 0.0 {
                za
            } else if w == 1.0 {
                zb
            } else {
                za + (zb - za) * w
            };
            if !z.is_finite() {
                return Err(CrgError::Data {
                    file: origin.into(),
                    message: format!(
                        "missing elevation on the {side} track at u = {} m, v = {v} m (data row {})",
                        self.u0_m + r as f64 * self.du_m,
                        r + 1
                    ),
                });
            }
            out.push(z);
        }
        Ok(out)
    }
}

/// `terrain` from `from_m` to at least `to_m` as an OpenCRG file: `KDBI`
/// (doubles, so a run on it reads the same bits), two long sections at
/// `v_right_m` and `v_left_m`.
pub fn to_crg(t: &Terrain, from_m: f64, to_m: f64, v_right_m: f64, v_left_m: f64) -> Vec<u8> {
    let ds = t.grid_m();
    let (k0, k1) = t.grid_span(from_m, to_m);
    let u0 = t.grid_s(k0);
    let rows: Vec<[f64; 2]> = (k0..=k1).map(|k| t.sample(t.grid_s(k)).q_m).collect();
    let kv = |k: &str, v: f64| format!("{k:<25}= {v:?}\n");
    let mut h = String::from("$CT\n");
    h += &format!("Two wheel tracks of {}, written by roller-hil {}\n$\n", t.origin, env!("CARGO_PKG_VERSION"));
    h += "$ROAD_CRG\n";
    h += &kv("REFERENCE_LINE_START_U", u0);
    h += &kv("REFERENCE_LINE_END_U", u0 + (k1 - k0) as f64 * ds);
    h += &kv("REFERENCE_LINE_INCREMENT", ds);
    h += &kv("LONG_SECTION_V_RIGHT", v_right_m);
    h += &kv("LONG_SECTION_V_LEFT", v_left_m);
    h += &kv("LONG_SECTION_V_INCREMENT", v_left_m - v_right_m);
    h += "$\n$KD_DEFINITION\n#:KDBI\n";
    h += &format!("U:reference line u,m,{u0:?},{ds:?}\nD:long section 1,m\nD:long section 2,m\n$\n");
    h += &"$".repeat(80);
    h.push('\n');
    let mut out = h.into_bytes();
    let mut n = 0;
    for r in &rows {
        for v in r {
            out.extend_from_slice(&v.to_be_bytes());
            n += 1;
        }
    }
    while n % 10 != 0 {
        out.extend_from_slice(&f64::NAN.to_be_bytes());
        n += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The layout of the ASAM `handmade_straight.crg` example, LRFI, with
    /// our own numbers: 7 long sections, 4 rows, one missing value.
    fn lrfi() -> String {
        let mut s = String::from(
            "$CT\nexample\n$\n$ROAD_CRG ! road\nreference_line_start_u = 0.0\nREFERENCE_LINE_END_U = 3.0\nREFERENCE_LINE_INCREMENT = 1.0\nLONG_SECTION_V_RIGHT = -1.50\nLONG_SECTION_V_LEFT = 1.50\nLONG_SECTION_V_INCREMENT = 0.50\n$!****\n$KD_Definition\n#:LRFI\nU:reference line u,m,0,1.0\n",
        );
        for k in 1..=7 {
            s += &format!("D:long section {k},m\n");
        }
        s += "$!****\n* comment\n";
        s += &"$".repeat(80);
        s += "\n";
        let rows = [
            " 0.0100000 0.0000000 0.0000000 0.0000000 0.0000000 0.0000000 0.0200000",
            " 0.0110000 0.0000000 0.0000000 0.0111111 0.0000000 0.0000000 0.0210000",
            " *missing* 0.0010000 0.0000000 0.0000000 0.0000000 0.0000000 0.0220000",
            " 0.0130000 0.0020000 0.0000000 0.0000000 0.0000000-0.0111111 0.0230000",
        ];
        for r in rows {
            s += r;
            s += "\n";
        }
        s
    }

    #[test]
    fn an_lrfi_road_gives_its_long_sections() {
        let r = parse("r.crg", lrfi().as_bytes()).unwrap();
        assert_eq!((r.u0_m, r.du_m, r.format, r.z_m.len()), (0.0, 1.0, Format::Lrfi, 4));
        assert_eq!(r.v_m, [-1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5]);
        assert!(r.z_m[2][0].is_nan());
        assert_eq!(r.z_m[3][5], -0.0111111);
        // Tracks at v = -1.25 (between sections 1 and 2) and +1.5 (section 7).
        let e = r.terrain("r", -1.25, 1.5).unwrap_err().to_string();
        assert!(e.contains("missing elevation on the right track at u = 2 m, v = -1.25 m (data row 3)"), "{e}");
        let t = r.terrain("r", -1.0, 1.5).unwrap();
        let (right, left) = t.tracks();
        assert_eq!(right, [0.0, 0.0, 0.001, 0.002]);
        assert_eq!(left, [0.02, 0.021, 0.022, 0.023]);
        let t = r.terrain("r", -0.75, 1.25).unwrap();
        let (right, left) = t.tracks();
        assert!((right[3] - 0.001).abs() < 1e-15 && (left[3] - (0.023 - 0.0111111) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn an_export_reads_back_bit_for_bit() {
        let rt = parse("r.crg", lrfi().as_bytes()).unwrap().terrain("r", -1.0, 1.5).unwrap();
        let bytes = to_crg(&rt, 0.0, 3.0, -0.9, 0.9);
        let back = parse("x.crg", &bytes).unwrap();
        assert_eq!((back.format, back.v_m.clone(), back.z_m.len()), (Format::Kdbi, vec![-0.9, 0.9], 4));
        let t = back.terrain("x", -0.9, 0.9).unwrap();
        assert_eq!(t.tracks(), rt.tracks());
        assert!(back.warnings.is_empty(), "{:?}", back.warnings);
    }

    #[test]
    fn malformed_files_name_their_line() {
        let good = lrfi();
        let cases = [
            ("#:LRFI", "#:XYZW", "r.crg:13: data format `XYZW`"),
            ("LONG_SECTION_V_INCREMENT = 0.50", "LONG_SECTION_V_INCREMENT = 0.40", "r.crg:10: non-uniform v"),
            (" 0.0130000 0.0020000 0.0000000", " 0.0130000 0.0020000 0.000000", "r.crg:28: ragged row"),
            ("0.0210000\n", "0.0210000\n 0.0\n", "r.crg:27: ragged row: 4 characters"),
            (" 0.0110000 0.0000000", " 0.01100x0 0.0000000", "r.crg:26: value 1: `0.01100x0` is not a number"),
            ("REFERENCE_LINE_END_U = 3.0", "REFERENCE_LINE_END_U = 9.0", "4 data rows, but"),
            (
                "LONG_SECTION_V_RIGHT = -1.50",
                "LONG_SECTION_V_RIGHT = x",
                "r.crg:8: LONG_SECTION_V_RIGHT: `x` is not a number",
            ),
        ];
        for (from, to, want) in cases {
            assert!(good.contains(from), "{from}");
            let e = parse("r.crg", good.replacen(from, to, 1).as_bytes()).unwrap_err().to_string();
            assert!(e.starts_with(want) || e.contains(want), "{want}: {e}");
        }
        let no_inc =
            good.replacen("REFERENCE_LINE_INCREMENT = 1.0\n", "", 1).replacen("U:reference line u,m,0,1.0\n", "", 1);
        let e = parse("r.crg", no_inc.as_bytes()).unwrap_err().to_string();
        assert!(e.starts_with("r.crg:4: missing REFERENCE_LINE_INCREMENT"), "{e}");
        let e = parse("r.crg", b"$CT\nno separator\n$\n").unwrap_err().to_string();
        assert!(e.contains("no `$$$$` separator"), "{e}");
        let t = parse("r.crg", lrfi().as_bytes()).unwrap();
        let e = t.terrain("r", -1.0, 2.0).unwrap_err().to_string();
        assert!(e.contains("left track at v = 2 m lies outside"), "{e}");
    }

    #[test]
    fn binary_padding_and_truncation() {
        let rt = parse("r.crg", lrfi().as_bytes()).unwrap().terrain("r", -1.0, 1.5).unwrap();
        let bytes = to_crg(&rt, 0.0, 3.0, -0.9, 0.9);
        let e = parse("x.crg", &bytes[..bytes.len() - 8]).unwrap_err().to_string();
        assert!(e.contains("not a whole number of 80-byte records"), "{e}");
        // Without END_U the NaN padding is not taken for rows.
        let text = String::from_utf8_lossy(&bytes).into_owned();
        let cut = text.find("REFERENCE_LINE_END_U").unwrap();
        let line_end = cut + text[cut..].find('\n').unwrap() + 1;
        let mut b = bytes[..cut].to_vec();
        b.extend_from_slice(&bytes[line_end..]);
        assert_eq!(parse("x.crg", &b).unwrap().z_m.len(), 4);
    }

    #[test]
    fn a_latin1_letter_in_a_data_row_is_an_error_not_a_panic() {
        // Regression (fuzz: crg): `ÿ` decodes to two bytes, and the column
        // slice fell inside it.
        let mut bytes = lrfi().into_bytes();
        let at = bytes.windows(10).position(|w| w == b" 0.0110000").unwrap() + 3;
        bytes[at] = 0xFF;
        let e = parse("r.crg", &bytes).unwrap_err().to_string();
        assert!(e.contains("non-ASCII"), "{e}");
    }
}
