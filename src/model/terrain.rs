//! Two-track terrain: the seeded synthetic generator of MODEL.md §6 and
//! measured `s_m,left_m,right_m` profiles, both tabulated on a uniform grid.
//!
//! Pure: profiles arrive as text and leave as text; no file access here.
//! Track 1 is side 1 (`y = −b6`, the right side, CSV `right_m`); track 2 is
//! side 2 (`y = +b7`, the left side, CSV `left_m`). Elevation is positive up.

use std::f64::consts::PI;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha20Rng;
use realfft::RealFftPlanner;
use realfft::num_complex::Complex;

use super::params::TerrainSpec;

/// Why a terrain could not be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TerrainError {
    #[error("{file}:{line}: {message}")]
    Csv { file: String, line: usize, message: String },
    #[error("{file}:{line}: grid is not uniform: step {step_m} m, expected {expected_m} m (from the first two rows)")]
    NotUniform { file: String, line: usize, step_m: f64, expected_m: f64 },
    #[error("{file}: too short: {rows} data rows, need at least {min}")]
    TooShort { file: String, rows: usize, min: usize },
    #[error(
        "{file}: covers s = {have_from_m} .. {have_to_m} m, but this run needs s = {need_from_m:.3} .. {need_to_m:.3} m ({need_len_m:.3} m); pass --terrain-wrap to treat the profile as periodic"
    )]
    Coverage { file: String, have_from_m: f64, have_to_m: f64, need_from_m: f64, need_to_m: f64, need_len_m: f64 },
    #[error("terrain synthesis: {0}")]
    Synthesis(String),
}

/// `u.floor()`, bit for bit, without the libm call that baseline x86-64
/// (no SSE4.1 `roundsd`) makes of it: truncate, then step down for a
/// negative fraction. Integral values (and ±0, NaN, huge) return `u`.
#[inline(always)]
fn floor(u: f64) -> f64 {
    if !(u.abs() < 4.0e15) {
        return u.floor();
    }
    let t = (u as i64) as f64;
    if t == u {
        u
    } else if t > u {
        t - 1.0
    } else {
        t
    }
}

/// Below this `|u|` [`floor_lane`] is exact: `u` truncates into an `i32`.
const FLOOR_LANE_MAX: f64 = 2.0e9;

/// [`floor`] for `|u| < FLOOR_LANE_MAX`, through `i32` so that it runs as
/// vector lanes (x86-64 converts doubles to `i64` one at a time).
#[inline(always)]
fn floor_lane(u: f64) -> f64 {
    // A select, not `clamp`, so NaN becomes 0 too; the caller recomputes
    // every lane outside the range with [`floor`].
    let inside = if u.abs() < FLOOR_LANE_MAX { u } else { 0.0 };
    // SAFETY: |inside| < 2e9 < 2^31 and it is not NaN, so it truncates
    // into an `i32`; unlike `as`, no saturation code per lane.
    let t = unsafe { inside.to_int_unchecked::<i32>() } as f64;
    if t == u {
        u
    } else if t > u {
        t - 1.0
    } else {
        t
    }
}

/// Below this `|floor(u)|` the AVX2 lookup wraps `u` into the period
/// itself: the cell arithmetic is exact and the index fits an `i32`.
const WRAP_LANE_MAX: f64 = 2_147_483_648.0;

/// The tracks that [`Terrain::elevations_avx2`] computes (bit mask).
pub const TRACK_1: u8 = 1;
pub const TRACK_2: u8 = 2;
pub const BOTH_TRACKS: u8 = TRACK_1 | TRACK_2;

/// One tabulated point: elevations and slopes of both tracks.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Point {
    q_m: [f64; 2],
    dq_ds: [f64; 2],
}

/// Elevation and slope of both tracks at one distance.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TerrainSample {
    /// Elevation of tracks 1 and 2, m (positive up).
    pub q_m: [f64; 2],
    /// Slopes `dq/ds` of tracks 1 and 2, m/m.
    pub dq_ds: [f64; 2],
}

/// A two-track profile on a uniform grid, interpolated linearly.
#[derive(Debug, Clone, PartialEq)]
pub struct Terrain {
    s0_m: f64,
    ds_m: f64,
    periodic: bool,
    points: Vec<Point>,
    /// Per grid cell `i`: both tracks' elevations at point `i` and their
    /// rise to the next point (`i + 1`, wrapping when periodic), so that an
    /// elevation lookup reads one 32-byte entry and does no subtraction;
    /// the rise is the difference the interpolation took, so the same bits.
    cells: Vec<[f64; 4]>,
    /// Where the profile came from, for messages.
    pub origin: String,
}

/// The three comma-separated fields of a profile row, trimmed, or how many
/// fields it has. One pass over the bytes: `split(',')` (a `memchr` per
/// field), a vector per row and `trim`'s Unicode scan were half the cost of
/// reading a 2.2 MB profile.
fn three_fields(line: &str) -> Result<[&str; 3], usize> {
    let mut commas = [0usize; 2];
    let mut n = 0;
    for (i, b) in line.bytes().enumerate() {
        if b == b',' {
            if n < 2 {
                commas[n] = i;
            }
            n += 1;
        }
    }
    if n != 2 {
        return Err(n + 1);
    }
    let [a, b] = commas;
    Ok([trim(&line[..a]), trim(&line[a + 1..b]), trim(&line[b + 1..])])
}

/// `str::trim`, without its Unicode scan when both ends are visible ASCII
/// (every field of a written profile).
fn trim(f: &str) -> &str {
    let plain = |b: Option<&u8>| b.is_some_and(|b| b.is_ascii_graphic());
    if plain(f.as_bytes().first()) && plain(f.as_bytes().last()) { f } else { f.trim() }
}

impl Terrain {
    /// Grid spacing, m.
    pub fn grid_m(&self) -> f64 {
        self.ds_m
    }

    /// First and last tabulated distance, m.
    pub fn range_m(&self) -> (f64, f64) {
        (self.s0_m, self.s0_m + (self.points.len() - 1) as f64 * self.ds_m)
    }

    /// Whether lookups wrap with period `len·ds`.
    pub fn is_periodic(&self) -> bool {
        self.periodic
    }

    /// Makes lookups wrap (period = number of rows × grid).
    pub fn into_periodic(self) -> Self {
        Terrain::new(self.s0_m, self.ds_m, true, self.points, self.origin)
    }

    fn new(s0_m: f64, ds_m: f64, periodic: bool, points: Vec<Point>, origin: String) -> Self {
        let n = points.len();
        let cells = (0..n)
            .map(|i| {
                let next = if i + 1 < n {
                    i + 1
                } else if periodic {
                    0
                } else {
                    i
                };
                let (a, b) = (points[i].q_m, points[next].q_m);
                [a[0], a[1], b[0] - a[0], b[1] - a[1]]
            })
            .collect();
        Self { s0_m, ds_m, periodic, points, cells, origin }
    }

    /// Refuses a non-periodic profile that does not cover `[from, to]`.
    pub fn check_covers(&self, from_m: f64, to_m: f64) -> Result<(), TerrainError> {
        if self.periodic {
            return Ok(());
        }
        let (a, b) = self.range_m();
        if from_m < a - 1e-9 || to_m > b + 1e-9 {
            return Err(TerrainError::Coverage {
                file: self.origin.clone(),
                have_from_m: a,
                have_to_m: b,
                need_from_m: from_m,
                need_to_m: to_m,
                need_len_m: to_m - from_m,
            });
        }
        Ok(())
    }

    /// Linear interpolation at distance `s_m`. Real-time safe.
    #[inline]
    pub fn sample(&self, s_m: f64) -> TerrainSample {
        let (a, b, frac) = self.cell(s_m);
        let lerp = |x: f64, y: f64| x + (y - x) * frac;
        TerrainSample {
            q_m: [lerp(a.q_m[0], b.q_m[0]), lerp(a.q_m[1], b.q_m[1])],
            dq_ds: [lerp(a.dq_ds[0], b.dq_ds[0]), lerp(a.dq_ds[1], b.dq_ds[1])],
        }
    }

    /// The elevations of [`Terrain::sample`] alone (the Bekker integrals
    /// read them at every Gauss node and need no slope). Real-time safe.
    #[inline(always)]
    pub fn elevation(&self, s_m: f64) -> [f64; 2] {
        let u = (s_m - self.s0_m) / self.ds_m;
        let (i, frac) = self.cell_index(u, floor(u));
        let c = &self.cells[i];
        [c[0] + c[2] * frac, c[1] + c[3] * frac]
    }

    /// [`Terrain::elevation`] at `N` distances at once (the Gauss nodes of
    /// a contact part), as track arrays `out[track][node]`: the grid
    /// position and its floor run as vector lanes, the table reads and
    /// interpolation overlap. Same bits as one [`Terrain::elevation`] per
    /// node.
    #[inline(always)]
    pub fn elevations<const N: usize>(&self, s_m: &[f64; N], out: &mut [[f64; N]; 2]) {
        let mut u = [0.0; N];
        let mut fl = [0.0; N];
        for k in 0..N {
            u[k] = (s_m[k] - self.s0_m) / self.ds_m;
        }
        let mut in_lane_range = true;
        let mut in_first_period = self.periodic;
        let n = self.points.len() as f64;
        for k in 0..N {
            fl[k] = floor_lane(u[k]);
            // `&`, not `&&`: vector compares, no branch per node.
            in_lane_range &= u[k].abs() < FLOOR_LANE_MAX;
            in_first_period &= (0.0 <= fl[k]) & (fl[k] < n);
        }
        if !in_lane_range {
            for k in 0..N {
                if !(u[k].abs() < FLOOR_LANE_MAX) {
                    fl[k] = floor(u[k]);
                }
            }
        }
        // Both flags: a lane beyond the lane range has a placeholder `fl`
        // from `floor_lane`, so only the general path below may read it.
        if in_first_period && in_lane_range {
            // The common case on a periodic profile, as `cell_index` would
            // find it: every node in the first period, cell `fl`.
            for k in 0..N {
                // SAFETY: `in_first_period` holds, so 0 ≤ fl[k] < n, an
                // integer below 2^31; `cells` has one entry per point.
                let c = unsafe { self.cells.get_unchecked(fl[k].to_int_unchecked::<i32>() as usize) };
                let frac = u[k] - fl[k];
                out[0][k] = c[0] + c[2] * frac;
                out[1][k] = c[1] + c[3] * frac;
            }
            return;
        }
        for k in 0..N {
            let (i, frac) = self.cell_index(u[k], fl[k]);
            let c = &self.cells[i];
            out[0][k] = c[0] + c[2] * frac;
            out[1][k] = c[1] + c[3] * frac;
        }
    }

    /// [`Terrain::elevations`], not inlined: the soil kernel's fallback,
    /// kept out of its hot code (six inlined copies were a third of it).
    #[inline(never)]
    pub fn elevations_out_of_line<const N: usize>(&self, s_m: &[f64; N], out: &mut [[f64; N]; 2]) {
        self.elevations(s_m, out)
    }

    /// [`Terrain::elevations`] on AVX2, four nodes per vector (one 32-byte load per node's cell),
    /// of the tracks in `TRACKS` ([`TRACK_1`], [`TRACK_2`] or [`BOTH_TRACKS`];
    /// the other track's row of `out` is left as it was, except on the
    /// fallback, which writes both). A tyre reads one track, and computing
    /// the other was 1.5-2 % of a tick:
    /// the same subtraction, division, floor, wrap into the period and
    /// interpolation, so the same bits (no FMA: a separate multiply and
    /// add). As scalar loads, the table reads were most of the lookup's
    /// instructions. A batch with a node 2^31 grid steps away goes to
    /// [`Terrain::elevations`]; open profiles (a measured road file) and
    /// periodic ones both stay here.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline]
    pub unsafe fn elevations_avx2<const N: usize, const TRACKS: u8>(&self, s_m: &[f64; N], out: &mut [[f64; N]; 2]) {
        use std::arch::x86_64::*;
        let n = self.points.len();
        if !N.is_multiple_of(4) || n < 2 || n >= i32::MAX as usize / 4 {
            return self.elevations_out_of_line(s_m, out);
        }
        let (one, last, first_of_last) =
            (_mm256_set1_pd(1.0), _mm256_set1_pd((n - 1) as f64), _mm256_set1_pd((n - 2) as f64));
        let (s0, ds) = (_mm256_set1_pd(self.s0_m), _mm256_set1_pd(self.ds_m));
        let (zero, top, inv_n) = (_mm256_setzero_pd(), _mm256_set1_pd(n as f64), _mm256_set1_pd(1.0 / n as f64));
        let far = _mm256_set1_pd(WRAP_LANE_MAX);
        let base = self.cells.as_ptr() as *const f64;
        for k in (0..N).step_by(4) {
            // SAFETY: k + 4 ≤ N.
            let s = unsafe { _mm256_loadu_pd(s_m.as_ptr().add(k)) };
            let u = _mm256_div_pd(_mm256_sub_pd(s, s0), ds);
            let fl = _mm256_floor_pd(u);
            // 0 ≤ fl < n on every lane (false for NaN: ordered compares),
            // which implies the lane range below, since n < 2^29.
            let in_table = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(fl, zero), _mm256_cmp_pd::<_CMP_LT_OQ>(fl, top));
            let all_in_table = _mm256_movemask_pd(in_table) == 0b1111;
            // |fl| < 2^31 on every lane; false for NaN.
            let abs = _mm256_andnot_pd(_mm256_set1_pd(-0.0), fl);
            if !all_in_table && _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(abs, far)) != 0b1111 {
                // It rewrites every node, those stored so far included.
                return self.elevations_out_of_line(s_m, out);
            }
            let frac = _mm256_sub_pd(u, fl);
            let (i, frac) = if self.periodic && all_in_table {
                // Every node in the first period, cell `fl` itself, as
                // `cell_index` (the wrap below would give `fl` too).
                (fl, frac)
            } else if self.periodic {
                // The cell is `fl` wrapped into the period, as `cell_index`'s
                // `rem_euclid`: fl − n·floor(fl/n), exact in doubles for these
                // integers; the estimate of floor(fl/n) may be one off near a
                // multiple of n, which the two steps after it correct.
                let i = _mm256_sub_pd(fl, _mm256_mul_pd(_mm256_floor_pd(_mm256_mul_pd(fl, inv_n)), top));
                let i = _mm256_add_pd(i, _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(i, zero), top));
                (_mm256_sub_pd(i, _mm256_and_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(i, top), top)), frac)
            } else {
                // Off an open profile's ends, as `cell_index`: the first
                // cell at fraction 0, the last at fraction 1.
                let before = _mm256_cmp_pd::<_CMP_LT_OQ>(fl, zero);
                let beyond = _mm256_cmp_pd::<_CMP_GE_OQ>(fl, last);
                let i = _mm256_blendv_pd(_mm256_blendv_pd(fl, zero, before), first_of_last, beyond);
                (i, _mm256_blendv_pd(_mm256_blendv_pd(frac, zero, before), one, beyond))
            };
            // Cell i's values start at f64 offset 4i < 2^31 (n checked above),
            // read as `u32`: 0 ≤ i, and a zero-extended index needs no
            // sign extension per lane on the way to an address.
            // SAFETY: an __m128i is four u32, any bits valid.
            let at: [u32; 4] = unsafe { std::mem::transmute(_mm_slli_epi32::<2>(_mm256_cvttpd_epi32(i))) };
            // One 32-byte load per node (a cell is four f64), transposed
            // into the four columns: cheaper than a gather per column.
            // SAFETY: each lane's cell is in 0..n and `cells` holds n
            // entries of four f64, so base + 4i .. base + 4i + 4 is in bounds.
            let row = |j: usize| unsafe { _mm256_loadu_pd(base.add(at[j] as usize)) };
            let (r0, r1, r2, r3) = (row(0), row(1), row(2), row(3));
            let (t0, t1) = (_mm256_unpacklo_pd(r0, r1), _mm256_unpackhi_pd(r0, r1));
            let (t2, t3) = (_mm256_unpacklo_pd(r2, r3), _mm256_unpackhi_pd(r2, r3));
            let c0 = _mm256_permute2f128_pd::<0x20>(t0, t2);
            let c1 = _mm256_permute2f128_pd::<0x20>(t1, t3);
            let c2 = _mm256_permute2f128_pd::<0x31>(t0, t2);
            let c3 = _mm256_permute2f128_pd::<0x31>(t1, t3);
            // SAFETY (both stores): k + 4 ≤ N.
            if TRACKS & TRACK_1 != 0 {
                let left = _mm256_add_pd(c0, _mm256_mul_pd(c2, frac));
                unsafe { _mm256_storeu_pd(out[0].as_mut_ptr().add(k), left) };
            }
            if TRACKS & TRACK_2 != 0 {
                let right = _mm256_add_pd(c1, _mm256_mul_pd(c3, frac));
                unsafe { _mm256_storeu_pd(out[1].as_mut_ptr().add(k), right) };
            }
        }
    }

    /// The grid points either side of `s_m` and the fraction between them.
    #[inline(always)]
    fn cell(&self, s_m: f64) -> (&Point, &Point, f64) {
        let u = (s_m - self.s0_m) / self.ds_m;
        self.cell_at(u, floor(u))
    }

    /// [`Terrain::cell`] from the grid position `u` and its floor `fl`.
    #[inline(always)]
    fn cell_at(&self, u: f64, fl: f64) -> (&Point, &Point, f64) {
        let (i, frac) = self.cell_index(u, fl);
        let next = if i + 1 == self.points.len() { 0 } else { i + 1 };
        (&self.points[i], &self.points[next], frac)
    }

    /// The cell `i` (between points `i` and `i + 1`) holding grid position
    /// `u` with floor `fl`, and the fraction into it; off an open profile's
    /// ends the first or last cell at fraction 0 or 1.
    #[inline(always)]
    fn cell_index(&self, u: f64, fl: f64) -> (usize, f64) {
        let n = self.points.len();
        if self.periodic {
            // The remainder (an integer division) only when the point
            // really lies outside the first period.
            let i = if (0.0..n as f64).contains(&fl) { fl as usize } else { (fl as i64).rem_euclid(n as i64) as usize };
            (i, u - fl)
        } else if fl < 0.0 {
            (0, 0.0)
        } else if fl as usize >= n - 1 {
            (n - 2, 1.0)
        } else {
            (fl as usize, u - fl)
        }
    }

    /// Grid indices `(k0, k1)` from at or before `from_m` to at or after
    /// `to_m` (the span an export writes).
    pub fn grid_span(&self, from_m: f64, to_m: f64) -> (i64, i64) {
        (((from_m - self.s0_m) / self.ds_m).floor() as i64, ((to_m - self.s0_m) / self.ds_m).ceil() as i64)
    }

    /// Distance of grid index `k`, m.
    pub fn grid_s(&self, k: i64) -> f64 {
        self.s0_m + k as f64 * self.ds_m
    }

    /// The profile in the CSV format [`Terrain::from_csv`] reads, from
    /// `from_m` to at least `to_m` on this terrain's grid.
    pub fn to_csv(&self, from_m: f64, to_m: f64) -> String {
        let (k0, k1) = self.grid_span(from_m, to_m);
        let mut out = String::with_capacity(((k1 - k0).max(0) as usize + 1) * 48);
        out.push_str("s_m,left_m,right_m\n");
        for k in k0..=k1 {
            let s = self.grid_s(k);
            let p = self.sample(s);
            out.push_str(&format!("{s:.6},{:e},{:e}\n", p.q_m[1], p.q_m[0]));
        }
        out
    }

    /// Parses a measured profile: header `s_m,left_m,right_m`, then rows on a
    /// uniform grid. Slopes come from central differences (one-sided at the
    /// ends, wrapped when the profile is later made periodic).
    pub fn from_csv(file: &str, text: &str) -> Result<Self, TerrainError> {
        let err = |line: usize, message: String| TerrainError::Csv { file: file.into(), line, message };
        let mut lines = text.lines().enumerate().filter(|(_, l)| !trim(l).is_empty() && !l.starts_with('#'));
        let (hl, header) = lines.next().ok_or_else(|| err(1, "empty file".into()))?;
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        if cols != ["s_m", "left_m", "right_m"] {
            return Err(err(hl + 1, format!("header must be `s_m,left_m,right_m`, found `{}`", header.trim())));
        }
        // Rows are at least 6 bytes (`0,0,0\n`); a typical export's ~50.
        let rows_guess = text.len() / 48;
        let mut s = Vec::with_capacity(rows_guess);
        let mut pts = Vec::with_capacity(rows_guess);
        for (ln, line) in lines {
            let mut vals = [0.0; 3];
            let fields =
                three_fields(line).map_err(|found| err(ln + 1, format!("expected 3 fields, found {found}")))?;
            for (k, f) in fields.iter().enumerate() {
                let v: f64 =
                    f.parse().map_err(|_| err(ln + 1, format!("column `{}`: `{f}` is not a number", cols[k])))?;
                if !v.is_finite() {
                    return Err(err(ln + 1, format!("column `{}`: value `{f}` is not finite", cols[k])));
                }
                vals[k] = v;
            }
            s.push((ln + 1, vals[0]));
            pts.push(Point { q_m: [vals[2], vals[1]], dq_ds: [0.0; 2] });
        }
        if pts.len() < 3 {
            return Err(TerrainError::TooShort { file: file.into(), rows: pts.len(), min: 3 });
        }
        let ds = s[1].1 - s[0].1;
        if !(ds > 0.0) {
            return Err(TerrainError::NotUniform { file: file.into(), line: s[1].0, step_m: ds, expected_m: ds.abs() });
        }
        for w in s.windows(2) {
            let step = w[1].1 - w[0].1;
            // Grids written with 6 decimals round to 1e-6 m; allow that.
            if (step - ds).abs() > 1e-6 * ds.max(1e-3) + 2e-6 {
                return Err(TerrainError::NotUniform { file: file.into(), line: w[1].0, step_m: step, expected_m: ds });
            }
        }
        // The grid spacing is re-derived from the whole span so rounding in
        // the s column does not accumulate.
        let ds = (s[s.len() - 1].1 - s[0].1) / (s.len() - 1) as f64;
        let mut t = Terrain::new(s[0].1, ds, false, pts, file.to_string());
        t.finite_difference_slopes(false);
        Ok(t)
    }

    /// A measured profile from its two tracks on a uniform grid from
    /// `s0_m` with step `ds_m` (slopes by central differences, as
    /// [`Terrain::from_csv`]); every value must be finite.
    pub fn from_tracks(
        origin: &str,
        s0_m: f64,
        ds_m: f64,
        right_m: &[f64],
        left_m: &[f64],
    ) -> Result<Self, TerrainError> {
        let n = right_m.len().min(left_m.len());
        if n < 3 {
            return Err(TerrainError::TooShort { file: origin.into(), rows: n, min: 3 });
        }
        if !(ds_m > 0.0 && ds_m.is_finite() && s0_m.is_finite()) {
            return Err(TerrainError::NotUniform { file: origin.into(), line: 0, step_m: ds_m, expected_m: ds_m });
        }
        let points =
            right_m[..n].iter().zip(&left_m[..n]).map(|(r, l)| Point { q_m: [*r, *l], dq_ds: [0.0; 2] }).collect();
        let mut t = Terrain::new(s0_m, ds_m, false, points, origin.to_string());
        t.finite_difference_slopes(false);
        Ok(t)
    }

    /// Elevations of tracks 1 (right) and 2 (left) at every grid point.
    pub fn tracks(&self) -> (Vec<f64>, Vec<f64>) {
        (self.points.iter().map(|p| p.q_m[0]).collect(), self.points.iter().map(|p| p.q_m[1]).collect())
    }

    fn finite_difference_slopes(&mut self, wrap: bool) {
        let n = self.points.len();
        let q: Vec<[f64; 2]> = self.points.iter().map(|p| p.q_m).collect();
        for i in 0..n {
            let (a, b, span) = match (i, wrap) {
                (0, false) => (0, 1, 1.0),
                (i, false) if i == n - 1 => (n - 2, n - 1, 1.0),
                (i, _) => ((i + n - 1) % n, (i + 1) % n, 2.0),
            };
            for k in 0..2 {
                self.points[i].dq_ds[k] = (q[b][k] - q[a][k]) / (span * self.ds_m);
            }
        }
    }

    /// Makes a measured profile periodic, recomputing the end slopes across the seam.
    pub fn wrap_measured(self) -> Self {
        let mut t = self.into_periodic();
        t.finite_difference_slopes(true);
        t
    }

    /// The synthetic two-track profile of MODEL.md §6, seeded.
    ///
    /// Harmonic `i` has amplitude `A_i = √(2·S(iΔn)·Δn)`. Phases: for each
    /// `i` in turn the RNG (ChaCha20, stable across platforms) draws the
    /// track-1 phase uniform on [0, 2π), then a sign; track 2 uses
    /// `φ_i ± arccos(ρ_i)`, `ρ_i = exp(−a·Ω_i/π)`. One period is tabulated
    /// exactly by inverse real FFT (scalar rustfft, so every CPU gives the
    /// same bits), elevation and the analytic slope series alike.
    pub fn synthetic(spec: &TerrainSpec, seed: u64) -> Result<Self, TerrainError> {
        let m_f = spec.length_m / spec.grid_m;
        let m = m_f.round() as usize;
        if (m_f - m as f64).abs() > 1e-6 || !m.is_multiple_of(2) {
            return Err(TerrainError::Synthesis(format!(
                "length {} m is not an even number of {} m grid steps",
                spec.length_m, spec.grid_m
            )));
        }
        if spec.harmonics >= m / 2 {
            return Err(TerrainError::Synthesis(format!(
                "{} harmonics need a grid finer than {} m",
                spec.harmonics, spec.grid_m
            )));
        }
        let dn = 2.0 * PI / spec.length_m;
        let mut rng = ChaCha20Rng::seed_from_u64(seed);
        let mut planner = RealFftPlanner::<f64>::new();
        let c2r = planner.plan_fft_inverse(m);
        let mut spectra = [c2r.make_input_vec(), c2r.make_input_vec(), c2r.make_input_vec(), c2r.make_input_vec()];
        for i in 1..=spec.harmonics {
            let omega = i as f64 * dn;
            let s = spec.s0_m3 * libm::pow(omega / spec.omega0_rad_m, -spec.w0);
            let amp = libm::sqrt(2.0 * s * dn);
            let phi1 = rng.random::<f64>() * 2.0 * PI;
            let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let rho = libm::exp(-spec.coherence_a * omega / PI);
            let phi2 = phi1 + sign * libm::acos(rho);
            for (track, phi) in [phi1, phi2].into_iter().enumerate() {
                // Σ A sin(θ+φ) = Re Σ A e^{i(φ−π/2)} e^{iθ}; the inverse FFT
                // sums both Hermitian halves, hence A/2.
                let (sn, cs) = (libm::sin(phi), libm::cos(phi));
                spectra[track][i] = Complex::new(0.5 * amp * sn, -0.5 * amp * cs);
                spectra[2 + track][i] = Complex::new(0.5 * amp * omega * cs, 0.5 * amp * omega * sn);
            }
        }
        let mut cols = Vec::with_capacity(4);
        for spec_k in spectra.iter_mut() {
            let mut out = c2r.make_output_vec();
            c2r.process(spec_k, &mut out).map_err(|e| TerrainError::Synthesis(e.to_string()))?;
            cols.push(out);
        }
        let points = (0..m).map(|k| Point { q_m: [cols[0][k], cols[1][k]], dq_ds: [cols[2][k], cols[3][k]] }).collect();
        Ok(Terrain::new(0.0, spec.grid_m, true, points, format!("synthetic (seed {seed})")))
    }
}

/// The MODEL.md §6 target spectrum `S(Ω)`, m³.
pub fn target_psd_m3(spec: &TerrainSpec, omega_rad_m: f64) -> f64 {
    spec.s0_m3 * libm::pow(omega_rad_m / spec.omega0_rad_m, -spec.w0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_floor_is_floor_bit_for_bit() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut xs = vec![0.0, -0.0, 1.0, -1.0, 0.5, -0.5, 4.0e15, -4.5e15, 1e300, f64::NAN, f64::INFINITY, -1e-300];
        xs.extend((0..200_000).map(|_| rng.random_range(-1e6..1e6)));
        xs.extend((0..200_000).map(|_| (rng.random_range(-50_000i64..50_000) as f64) * 0.5));
        for x in xs {
            if x.abs() < FLOOR_LANE_MAX {
                assert_eq!(floor_lane(x).to_bits(), x.floor().to_bits(), "floor_lane({x:e})");
            }
            let (a, b) = (floor(x), x.floor());
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "floor({x:e}) = {a:e}, not {b:e}");
        }
    }

    #[test]
    fn elevation_is_the_sampled_elevation_on_and_off_the_period() {
        let t = Terrain::synthetic(&poor(), 4).unwrap();
        let (a, b) = t.range_m();
        for k in -3000..3000 {
            let s = a + (b - a) * k as f64 / 1000.0 + 1e-4;
            assert_eq!(t.elevation(s), t.sample(s).q_m, "s = {s}");
        }
        // Both batches give the same bits, on the period and off it.
        for k in -300..300 {
            let s: [f64; 12] = std::array::from_fn(|i| a + (b - a) * (k as f64 / 100.0 + i as f64 * 0.0137) - 0.3);
            assert_batches_are_elevation(&t, &s);
        }
        let open = Terrain::from_csv("t.csv", "s_m,left_m,right_m\n0,0.01,0.02\n0.5,0.03,-0.01\n1,0.0,0.04\n").unwrap();
        for k in -20..40 {
            let s: [f64; 12] = std::array::from_fn(|i| (k as f64 + i as f64 * 0.31) * 0.05);
            assert_batches_are_elevation(&open, &s);
        }
        // A node far off the period (the general path) and one NaN.
        let mut odd: [f64; 12] = std::array::from_fn(|i| a + 0.01 * i as f64);
        odd[7] = 3e9;
        assert_batches_are_elevation(&t, &odd);
        odd[5] = f64::NAN;
        let mut batch = [[0.0; 12]; 2];
        t.elevations(&odd, &mut batch);
        assert!(batch[0][5].is_nan() || t.elevation(f64::NAN)[0].to_bits() == batch[0][5].to_bits());
    }

    /// [`Terrain::elevations`] and, where the CPU has AVX2, its AVX2
    /// build: both bit for bit [`Terrain::elevation`] at every node.
    fn assert_batches_are_elevation(t: &Terrain, s: &[f64; 12]) {
        let same = |batch: &[[f64; 12]; 2], build: &str| {
            for i in 0..12 {
                let want = t.elevation(s[i]).map(f64::to_bits);
                assert_eq!([batch[0][i].to_bits(), batch[1][i].to_bits()], want, "{build}: s = {}", s[i]);
            }
        };
        let mut batch = [[0.0; 12]; 2];
        t.elevations(s, &mut batch);
        same(&batch, "baseline");
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            let mut wide = [[0.0; 12]; 2];
            // SAFETY: the CPU has AVX2, tested just above.
            unsafe { t.elevations_avx2::<12, BOTH_TRACKS>(s, &mut wide) };
            same(&wide, "avx2");
            // One track alone: the same bits, the other row untouched.
            let (mut one, mut two) = ([[7.0; 12]; 2], [[7.0; 12]; 2]);
            // SAFETY: as above.
            unsafe { t.elevations_avx2::<12, TRACK_1>(s, &mut one) };
            unsafe { t.elevations_avx2::<12, TRACK_2>(s, &mut two) };
            let fell_back = one[1] != [7.0; 12];
            assert!(fell_back || (two[0] == [7.0; 12]), "avx2: only the asked track is written");
            same(&[one[0], two[1]], "avx2, one track at a time");
        }
    }

    pub(crate) fn poor() -> TerrainSpec {
        TerrainSpec {
            w0: 2.14,
            s0_m3: 3782.5e-6,
            omega0_rad_m: 1.0 / (2.0 * PI),
            length_m: 84.0,
            harmonics: 1000,
            grid_m: 0.002,
            coherence_a: 1.89,
        }
    }

    /// Direct evaluation of the series, the definition the FFT must reproduce.
    fn direct(spec: &TerrainSpec, seed: u64, s: f64) -> [f64; 4] {
        let dn = 2.0 * PI / spec.length_m;
        let mut rng = ChaCha20Rng::seed_from_u64(seed);
        let mut acc = [0.0; 4];
        for i in 1..=spec.harmonics {
            let omega = i as f64 * dn;
            let amp = (2.0 * target_psd_m3(spec, omega) * dn).sqrt();
            let phi1 = rng.random::<f64>() * 2.0 * PI;
            let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let phi2 = phi1 + sign * (-spec.coherence_a * omega / PI).exp().acos();
            acc[0] += amp * (omega * s + phi1).sin();
            acc[1] += amp * (omega * s + phi2).sin();
            acc[2] += amp * omega * (omega * s + phi1).cos();
            acc[3] += amp * omega * (omega * s + phi2).cos();
        }
        acc
    }

    #[test]
    fn fft_tabulation_equals_the_series() {
        let spec = poor();
        let t = Terrain::synthetic(&spec, 42).unwrap();
        for k in [0usize, 1, 777, 20_000, 41_999] {
            let s = k as f64 * spec.grid_m;
            let d = direct(&spec, 42, s);
            let p = t.sample(s);
            for tr in 0..2 {
                assert!((p.q_m[tr] - d[tr]).abs() < 1e-12, "q{tr} at {s}: {} vs {}", p.q_m[tr], d[tr]);
                assert!((p.dq_ds[tr] - d[2 + tr]).abs() < 1e-10, "dq{tr} at {s}");
            }
        }
    }

    #[test]
    fn same_seed_same_bits_other_seed_differs() {
        let spec = poor();
        let a = Terrain::synthetic(&spec, 1).unwrap();
        let b = Terrain::synthetic(&spec, 1).unwrap();
        let c = Terrain::synthetic(&spec, 2).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.points, c.points);
    }

    #[test]
    fn periodic_lookup_wraps() {
        let t = Terrain::synthetic(&poor(), 3).unwrap();
        let (x, y) = (t.sample(1.2345), t.sample(1.2345 + 84.0));
        assert!((x.q_m[0] - y.q_m[0]).abs() < 1e-12);
    }

    #[test]
    fn csv_round_trip_and_errors() {
        let t = Terrain::synthetic(&poor(), 5).unwrap();
        let csv = t.to_csv(0.0, 3.0);
        let back = Terrain::from_csv("x.csv", &csv).unwrap();
        assert_eq!(back.range_m(), (0.0, 3.0));
        let (a, b) = (t.sample(1.001), back.sample(1.001));
        assert!((a.q_m[0] - b.q_m[0]).abs() < 1e-12 && (a.q_m[1] - b.q_m[1]).abs() < 1e-12);

        let bad = "s_m,left_m,right_m\n0,0,0\n0.1,0,0\n0.25,0,0\n";
        let e = Terrain::from_csv("g.csv", bad).unwrap_err().to_string();
        assert!(e.starts_with("g.csv:4: grid is not uniform"), "{e}");
        let e = Terrain::from_csv("n.csv", "s_m,left_m,right_m\n0,0,0\n0.1,abc,0\n0.2,0,0\n").unwrap_err().to_string();
        assert!(e.starts_with("n.csv:3: column `left_m`"), "{e}");
        let e = Terrain::from_csv("n.csv", "s_m,left_m,right_m\n0,0,0\n0.1,NaN,0\n0.2,0,0\n").unwrap_err().to_string();
        assert!(e.contains("not finite"), "{e}");
        let e = Terrain::from_csv("s.csv", "s_m,left_m,right_m\n0,0,0\n").unwrap_err().to_string();
        assert!(e.contains("too short"), "{e}");
        for (row, found) in [("0.1,0", 2), ("0.1,0,0,7", 4), ("0.1", 1), ("0.1,0,0,", 4)] {
            let text = format!("s_m,left_m,right_m\n0,0,0\n{row}\n0.2,0,0\n");
            let e = Terrain::from_csv("f.csv", &text).unwrap_err().to_string();
            assert!(e.starts_with(&format!("f.csv:3: expected 3 fields, found {found}")), "{e}");
        }
        let e = Terrain::from_csv("h.csv", "s,l,r\n0,0,0\n").unwrap_err().to_string();
        assert!(e.starts_with("h.csv:1: header"), "{e}");
        let e = back.check_covers(0.0, 5.0).unwrap_err().to_string();
        assert!(e.contains("5.000 m") && e.contains("--terrain-wrap"), "{e}");
        assert!(back.clone().wrap_measured().check_covers(0.0, 500.0).is_ok());
    }

    #[test]
    fn measured_slope_is_finite_difference() {
        let csv = "s_m,left_m,right_m\n0,0,0\n1,1,2\n2,4,4\n3,9,6\n";
        let t = Terrain::from_csv("p.csv", csv).unwrap();
        let p = t.sample(1.0);
        assert_eq!(p.q_m, [2.0, 1.0]);
        assert_eq!(p.dq_ds, [2.0, 2.0]); // central: (4-0)/2 left, (4-0)/2 right
    }
}
