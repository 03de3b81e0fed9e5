//! The drive-iteration files: the target (CSV of the four floor
//! accelerations), drives and responses (CSV), and the rig's FRF
//! (`frf.json`, with the rig's identity so that another rig's FRF is
//! refused).
//!
//! An adapter: parsing and writing only, every error naming the file and,
//! where there is one, the line. The numbers are `rig::drive`'s and
//! `analysis::frf`'s.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::analysis::frf::{C64, Frf};
use crate::analysis::record::FLOORS;
use crate::record::{Record, RecordError};
use crate::rig::description::ShakerRig;
use crate::rig::drive::Drive;

/// Why a drive-iteration file was refused.
#[derive(Debug, thiserror::Error)]
pub enum DriveFileError {
    #[error("{0}")]
    Record(#[from] RecordError),
    #[error("{file}: {message}")]
    Invalid { file: String, message: String },
    #[error("{file}: {source}")]
    Io { file: String, source: std::io::Error },
    #[error("{file}: not an FRF file: {source}")]
    Json { file: String, source: serde_json::Error },
}

fn invalid(file: &Path, message: String) -> DriveFileError {
    DriveFileError::Invalid { file: file.display().to_string(), message }
}

fn read(path: &Path) -> Result<String, DriveFileError> {
    std::fs::read_to_string(path).map_err(|source| DriveFileError::Io { file: path.display().to_string(), source })
}

/// Writes `text` to `path`, creating its directory.
fn write(path: &Path, text: &str) -> Result<(), DriveFileError> {
    let io = |source| DriveFileError::Io { file: path.display().to_string(), source };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    std::fs::write(path, text).map_err(io)
}

/// The four floor accelerations to reproduce, on the loop's time base.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    pub dt_s: f64,
    pub t0_s: f64,
    pub floors_m_s2: Vec<Vec<f64>>,
    /// The model's own rig setpoints (`rf_mount1..4_disp_m`), when the
    /// target is `simulate` output: played open loop, they show what the
    /// rig does without iteration.
    pub model_setpoints: Option<Drive>,
}

/// Shortest target accepted, s: the FRF's resolution needs several seconds.
pub const MIN_TARGET_S: f64 = 4.0;

/// Reads a target: any CSV with `t_s` and `floor1..4_accel_m_s2` (field
/// data, or `simulate` output), sampled at `rate_hz`.
pub fn read_target(path: &Path, rate_hz: f64) -> Result<Target, DriveFileError> {
    let rec = Record::from_csv(&path.display().to_string(), &read(path)?)?;
    if (rec.fs_hz - rate_hz).abs() > 1e-6 * rate_hz {
        return Err(invalid(
            path,
            format!("sampled at {:.6} Hz; the rig loop runs at {rate_hz} Hz (resample the target first)", rec.fs_hz),
        ));
    }
    let mut floors = Vec::with_capacity(4);
    for name in FLOORS {
        let c = rec.column(name).ok_or_else(|| invalid(path, format!("missing column `{name}` (line 1)")))?;
        floors.push(c.to_vec());
    }
    let span_s = rec.len() as f64 / rec.fs_hz;
    if span_s < MIN_TARGET_S {
        return Err(invalid(path, format!("{span_s:.3} s long; a target needs at least {MIN_TARGET_S} s")));
    }
    let sp: Option<Vec<Vec<f64>>> =
        (1..=4).map(|n| rec.column(&format!("rf_mount{n}_disp_m")).map(<[f64]>::to_vec)).collect();
    let model_setpoints =
        sp.map(|mut v| Drive { dt_s: 1.0 / rec.fs_hz, disp_m: std::array::from_fn(|i| std::mem::take(&mut v[i])) });
    Ok(Target { dt_s: 1.0 / rec.fs_hz, t0_s: rec.t_s[0], floors_m_s2: floors, model_setpoints })
}

/// `t_s` and per actuator the displacement, velocity and acceleration.
pub fn write_drive(path: &Path, d: &Drive, t0_s: f64) -> Result<(), DriveFileError> {
    let mut s = String::from("t_s");
    for n in 1..=4 {
        let _ = write!(s, ",act{n}_disp_m,act{n}_vel_m_s,act{n}_accel_m_s2");
    }
    s.push('\n');
    for k in 0..d.len() {
        let _ = write!(s, "{:.6}", t0_s + k as f64 * d.dt_s);
        for i in 0..4 {
            let _ = write!(s, ",{:e},{:e},{:e}", d.disp_m[i][k], d.vel_m_s(i, k), d.accel_m_s2(i, k));
        }
        s.push('\n');
    }
    write(path, &s)
}

/// A drive file as `write_drive` writes it (the displacement columns; the
/// velocity and acceleration sent are derived from them again).
pub fn read_drive(path: &Path, rate_hz: f64) -> Result<Drive, DriveFileError> {
    let rec = Record::from_csv(&path.display().to_string(), &read(path)?)?;
    if (rec.fs_hz - rate_hz).abs() > 1e-6 * rate_hz {
        return Err(invalid(path, format!("sampled at {:.6} Hz; the rig loop runs at {rate_hz} Hz", rec.fs_hz)));
    }
    let col = |n: usize| {
        let name = format!("act{n}_disp_m");
        rec.column(&name).map(<[f64]>::to_vec).ok_or_else(|| invalid(path, format!("missing column `{name}` (line 1)")))
    };
    Ok(Drive { dt_s: 1.0 / rec.fs_hz, disp_m: [col(1)?, col(2)?, col(3)?, col(4)?] })
}

/// The response on the target's time base: `t_s`, the four floors, the
/// seat when the rig sends it.
pub fn write_response(
    path: &Path,
    t0_s: f64,
    dt_s: f64,
    floors: &[Vec<f64>],
    seat: &[f64],
) -> Result<(), DriveFileError> {
    let mut s = String::from("t_s");
    for f in FLOORS {
        let _ = write!(s, ",{f}");
    }
    s.push_str(",seat_accel_m_s2\n");
    for k in 0..floors.first().map_or(0, Vec::len) {
        let _ = write!(s, "{:.6}", t0_s + k as f64 * dt_s);
        for f in floors {
            let _ = write!(s, ",{:e}", f[k]);
        }
        let _ = writeln!(s, ",{:e}", seat.get(k).copied().unwrap_or(f64::NAN));
    }
    write(path, &s)
}

/// Which rig an FRF belongs to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigIdentity {
    pub name: String,
    pub file: String,
    /// Actuator positions, cab frame, m.
    pub actuator_xy_m: Vec<[f64; 2]>,
}

impl RigIdentity {
    pub fn of(rig: &ShakerRig) -> Self {
        Self {
            name: rig.name.clone(),
            file: rig.file.clone(),
            actuator_xy_m: rig.actuators.iter().map(|a| [a.x_m, a.y_m]).collect(),
        }
    }

    /// Whether an FRF measured on `self` applies to `rig`: the same
    /// actuator count and positions (within 1 mm). The name may differ.
    pub fn matches(&self, rig: &ShakerRig) -> Result<(), String> {
        if self.actuator_xy_m.len() != rig.actuators.len() {
            return Err(format!("{} actuators, the rig file has {}", self.actuator_xy_m.len(), rig.actuators.len()));
        }
        for (i, (p, a)) in self.actuator_xy_m.iter().zip(&rig.actuators).enumerate() {
            if (p[0] - a.x_m).abs() > 1e-3 || (p[1] - a.y_m).abs() > 1e-3 {
                return Err(format!(
                    "actuator {} at ({}, {}) m, the rig file puts it at ({}, {}) m",
                    i + 1,
                    p[0],
                    p[1],
                    a.x_m,
                    a.y_m
                ));
            }
        }
        Ok(())
    }
}

/// `frf.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrfFile {
    pub what: String,
    pub rig: RigIdentity,
    pub date_utc: String,
    pub fs_hz: f64,
    pub segments: usize,
    pub drive_rms_m: Vec<f64>,
    pub inputs: Vec<String>,
    pub outputs: Vec<String>,
    pub f_hz: Vec<f64>,
    /// `[line][output][input]`.
    pub h_re: Vec<Vec<Vec<f64>>>,
    pub h_im: Vec<Vec<Vec<f64>>>,
    /// `[line][output]`.
    pub coherence: Vec<Vec<f64>>,
}

impl FrfFile {
    pub fn new(frf: &Frf, rig: &ShakerRig, fs_hz: f64, drive_rms_m: Vec<f64>, date_utc: String) -> Self {
        let part = |f: fn(&C64) -> f64| -> Vec<Vec<Vec<f64>>> {
            frf.h
                .iter()
                .map(|m| (0..m.nrows()).map(|o| (0..m.ncols()).map(|i| f(&m[(o, i)])).collect()).collect())
                .collect()
        };
        Self {
            what: "roller-hil rig FRF: floor acceleration (m/s^2) per actuator displacement (m), H1".into(),
            rig: RigIdentity::of(rig),
            date_utc,
            fs_hz,
            segments: frf.segments,
            drive_rms_m,
            inputs: (1..=4).map(|n| format!("act{n}_disp_m")).collect(),
            outputs: FLOORS.iter().map(|s| s.to_string()).collect(),
            f_hz: frf.f_hz.clone(),
            h_re: part(|c| c.re),
            h_im: part(|c| c.im),
            coherence: frf.coherence.clone(),
        }
    }

    /// The FRF back, checked for shape.
    pub fn frf(&self, path: &Path) -> Result<Frf, DriveFileError> {
        let (ni, no, nl) = (self.inputs.len(), self.outputs.len(), self.f_hz.len());
        let shaped = |a: &Vec<Vec<Vec<f64>>>| {
            a.len() == nl && a.iter().all(|m| m.len() == no && m.iter().all(|r| r.len() == ni))
        };
        if nl < 2 || ni == 0 || no == 0 || !shaped(&self.h_re) || !shaped(&self.h_im) || self.coherence.len() != nl {
            return Err(invalid(path, format!("inconsistent shape: {nl} lines, {no} outputs x {ni} inputs expected")));
        }
        let h = (0..nl)
            .map(|k| DMatrix::from_fn(no, ni, |o, i| C64::new(self.h_re[k][o][i], self.h_im[k][o][i])))
            .collect();
        Ok(Frf { f_hz: self.f_hz.clone(), h, coherence: self.coherence.clone(), segments: self.segments })
    }
}

pub fn write_frf(path: &Path, f: &FrfFile) -> Result<(), DriveFileError> {
    let text =
        serde_json::to_string(f).map_err(|source| DriveFileError::Json { file: path.display().to_string(), source })?;
    write(path, &text)
}

/// Reads `frf.json` and refuses one measured on another rig.
pub fn read_frf(path: &Path, rig: &ShakerRig) -> Result<(FrfFile, Frf), DriveFileError> {
    let f: FrfFile = serde_json::from_str(&read(path)?)
        .map_err(|source| DriveFileError::Json { file: path.display().to_string(), source })?;
    f.rig.matches(rig).map_err(|why| invalid(path, format!("measured on another rig (\"{}\"): {why}", f.rig.name)))?;
    let frf = f.frf(path)?;
    Ok((f, frf))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::frf::estimate_h1;
    use crate::config::shaker::{EMBEDDED_SHAKER, parse_shaker};

    fn tmp(name: &str, text: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("roller-hil-drive-files-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn target_csv(rate_hz: f64, rows: usize, bad_row: Option<usize>) -> String {
        let mut s = String::from("t_s,floor1_accel_m_s2,floor2_accel_m_s2,floor3_accel_m_s2,floor4_accel_m_s2\n");
        for k in 0..rows {
            let v = if Some(k) == bad_row { "NaN".to_string() } else { format!("{}", (k as f64 * 0.01).sin()) };
            s.push_str(&format!("{},{v},0.1,0.2,0.3\n", k as f64 / rate_hz));
        }
        s
    }

    #[test]
    fn a_bad_target_is_refused_with_its_file_and_line() {
        let ok = tmp("ok.csv", &target_csv(1000.0, 5000, None));
        assert_eq!(read_target(&ok, 1000.0).unwrap().floors_m_s2[0].len(), 5000);
        let rate = tmp("rate.csv", &target_csv(500.0, 5000, None));
        let e = read_target(&rate, 1000.0).unwrap_err().to_string();
        assert!(e.contains("rate.csv") && e.contains("500.0") && e.contains("1000 Hz"), "{e}");
        let nan = tmp("nan.csv", &target_csv(1000.0, 5000, Some(10)));
        let e = read_target(&nan, 1000.0).unwrap_err().to_string();
        assert!(e.contains("nan.csv:12:") && e.contains("floor1_accel_m_s2"), "{e}");
        let short = tmp("short.csv", &target_csv(1000.0, 3000, None));
        let e = read_target(&short, 1000.0).unwrap_err().to_string();
        assert!(e.contains("short.csv") && e.contains("at least 4 s"), "{e}");
        let missing = tmp("missing.csv", &target_csv(1000.0, 5000, None).replace("floor3_accel_m_s2", "floor3"));
        let e = read_target(&missing, 1000.0).unwrap_err().to_string();
        assert!(e.contains("missing.csv") && e.contains("`floor3_accel_m_s2`"), "{e}");
    }

    #[test]
    fn an_frf_of_another_rig_is_refused_and_one_of_this_rig_round_trips() {
        let rig = parse_shaker("r", EMBEDDED_SHAKER).unwrap();
        let x: Vec<Vec<f64>> = (0..4).map(|i| (0..2048).map(|k| ((k * (7 + i)) % 13) as f64 - 6.0).collect()).collect();
        let xs: Vec<&[f64]> = x.iter().map(Vec::as_slice).collect();
        let frf = estimate_h1(&xs, &xs, 1000.0, 256).unwrap();
        let f = FrfFile::new(&frf, &rig, 1000.0, vec![0.001; 4], "2026-12-17T00:00:00Z".into());
        let p = tmp("frf.json", "");
        write_frf(&p, &f).unwrap();
        let (back, h) = read_frf(&p, &rig).unwrap();
        assert_eq!((back, h.h.len()), (f.clone(), frf.h.len()));
        let mut other = rig.clone();
        other.actuators[2].x_m += 0.05;
        let e = read_frf(&p, &other).unwrap_err().to_string();
        assert!(e.contains("frf.json") && e.contains("another rig") && e.contains("actuator 3"), "{e}");
        let cut = tmp("cut.json", &std::fs::read_to_string(&p).unwrap()[..500]);
        assert!(read_frf(&cut, &rig).unwrap_err().to_string().contains("cut.json: not an FRF file"));
    }
}
