//! Terrain synthesis against MODEL.md §6, and measured-profile handling.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use roller_hil::analysis::psd::welch;
use roller_hil::model::Terrain;
use roller_hil::model::terrain::target_psd_m3;

/// Octave-band power of the Welch PSD, averaged over `seeds`, over the
/// target's band power: `(lo, hi, ratio)` for each band and track.
fn band_ratios(seeds: std::ops::Range<u64>, nseg: usize, lo0: f64) -> Vec<(usize, f64, f64, f64)> {
    let (_, s) = common::preset("travel");
    let spec = &s.terrain;
    let n = (spec.length_m / spec.grid_m).round() as usize;
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut mean: Vec<Vec<f64>> = vec![Vec::new(); 2];
    let mut freqs = Vec::new();
    let count = (seeds.end - seeds.start) as f64;
    for seed in seeds {
        let t = Terrain::synthetic(spec, seed).unwrap();
        for track in 0..2 {
            let q: Vec<f64> = (0..n).map(|k| t.sample(k as f64 * spec.grid_m).q_m[track]).collect();
            // Spatial sampling in samples per metre: PSD in m²/(cycle/m).
            let p = welch(&q, 1.0 / spec.grid_m, nseg).unwrap();
            mean[track].resize(p.value.len(), 0.0);
            for (m, v) in mean[track].iter_mut().zip(&p.value) {
                *m += v / count;
            }
            freqs = p.f;
        }
    }
    let omega_max = spec.harmonics as f64 * two_pi / spec.length_m;
    let mut out = Vec::new();
    for (track, psd) in mean.iter().enumerate() {
        let mut lo = lo0;
        while lo < omega_max {
            let hi = (2.0 * lo).min(omega_max * 1.0001);
            let (mut got, mut want) = (0.0, 0.0);
            for (f, v) in freqs.iter().zip(psd) {
                let omega = two_pi * f;
                if omega >= lo && omega < hi {
                    // S(f)·df = S(Ω)·dΩ with Ω = 2πf.
                    got += v;
                    want += target_psd_m3(spec, omega) * two_pi;
                }
            }
            out.push((track, lo, hi, got / want));
            lo = hi;
        }
    }
    out
}

#[test]
fn synthetic_terrain_psd_matches_model_md_within_5_percent_over_its_band() {
    // A realistic Welch estimate (21 m segments, 7 per period), averaged over
    // an ensemble of seeds, in octave bands from 2.4 rad/m to the last harmonic.
    let ratios = band_ratios(0..16, 10_500, 2.4);
    assert!(ratios.len() >= 10);
    for (track, lo, hi, r) in ratios {
        assert!((r - 1.0).abs() < 0.05, "track {}, band {lo:.2}..{hi:.2} rad/m: ratio {r:.4}", track + 1);
    }
}

#[test]
fn long_wave_harmonics_carry_exactly_the_model_md_power() {
    // Below 2.4 rad/m a 21 m Welch segment cannot resolve the harmonics (and
    // a single-period Hann estimate is dominated by the random phases), so
    // the profile's exact line spectrum over one period is checked instead:
    // harmonic i must carry S(iΔn)·Δn of variance.
    let (_, s) = common::preset("travel");
    let spec = &s.terrain;
    let t = Terrain::synthetic(spec, 11).unwrap();
    let n = 42_000;
    let dn = 2.0 * std::f64::consts::PI / spec.length_m;
    for track in 0..2 {
        let mut q: Vec<f64> = (0..n).map(|k| t.sample(k as f64 * spec.grid_m).q_m[track]).collect();
        let fft = realfft::RealFftPlanner::<f64>::new().plan_fft_forward(n);
        let mut x = fft.make_output_vec();
        fft.process(&mut q, &mut x).unwrap();
        for i in 1..=32 {
            let variance = 2.0 * x[i].norm_sqr() / (n as f64 * n as f64);
            let want = target_psd_m3(spec, i as f64 * dn) * dn;
            assert!((variance / want - 1.0).abs() < 1e-6, "track {} harmonic {i}: {variance} vs {want}", track + 1);
        }
    }
}

#[test]
fn a_wrong_slope_fails_the_psd_check() {
    // The same comparison against a spectrum of slope 2.0 instead of 2.14
    // must fail, or the check above proves nothing.
    let (_, mut s) = common::preset("travel");
    s.terrain.w0 = 2.0;
    let t = Terrain::synthetic(&s.terrain, 0).unwrap();
    let q: Vec<f64> = (0..42_000).map(|k| t.sample(k as f64 * 0.002).q_m[0]).collect();
    let p = welch(&q, 500.0, 10_500).unwrap();
    let (_, poor) = common::preset("travel");
    let two_pi = 2.0 * std::f64::consts::PI;
    let band = |lo: f64, hi: f64| {
        let (mut g, mut w) = (0.0, 0.0);
        for (f, v) in p.f.iter().zip(&p.value) {
            if two_pi * f >= lo && two_pi * f < hi {
                g += v;
                w += target_psd_m3(&poor.terrain, two_pi * f) * two_pi;
            }
        }
        g / w
    };
    assert!(band(38.4, 76.8) > 1.3, "slope error shows at short waves");
}

#[test]
fn tracks_are_coherent_at_long_waves_and_independent_at_short_ones() {
    let (_, s) = common::preset("travel");
    let t = Terrain::synthetic(&s.terrain, 3).unwrap();
    // Difference between tracks: small for a long-wave low-pass, large for short waves.
    let n = 42_000;
    let q: Vec<[f64; 2]> = (0..n).map(|k| t.sample(k as f64 * 0.002).q_m).collect();
    let corr = |a: &[f64], b: &[f64]| {
        let (ma, mb) = (a.iter().sum::<f64>() / a.len() as f64, b.iter().sum::<f64>() / b.len() as f64);
        let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
        let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
        let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
        cov / (va * vb).sqrt()
    };
    let q1: Vec<f64> = q.iter().map(|p| p[0]).collect();
    let q2: Vec<f64> = q.iter().map(|p| p[1]).collect();
    // Short waves: the slope is dominated by them.
    let d1: Vec<f64> = q1.windows(2).map(|w| w[1] - w[0]).collect();
    let d2: Vec<f64> = q2.windows(2).map(|w| w[1] - w[0]).collect();
    let (c_elev, c_slope) = (corr(&q1, &q2), corr(&d1, &d2));
    assert!(c_elev > 0.8, "elevation correlation {c_elev}");
    assert!(c_slope.abs() < 0.2, "slope correlation {c_slope}");
}
