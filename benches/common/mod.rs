//! What the benchmarks share: a description of the host CPU for their
//! results files. It reads `/proc/cpuinfo` only, and measures nothing.
//!
//! Why more than the model name: this project's VMs report "AMD EPYC" for
//! both Zen 3 (family 25, model 1) and Zen 4 (family 25, model 17) hosts,
//! whose model step differs by 2-2.5x, so a figure without the family and
//! model cannot be compared with another.
//!
//! Its tests are in `tests/bench_common.rs`: a `harness = false` bench
//! target runs its `main`, never its tests.

/// `"<model name> (family F, model M, stepping S; avx2, fma, avx512f)"`, or
/// `"unknown"` where `/proc/cpuinfo` cannot be read.
pub fn cpu_description() -> String {
    match std::fs::read_to_string("/proc/cpuinfo") {
        Ok(text) => describe(&text),
        Err(_) => "unknown".into(),
    }
}

/// The description of the first processor in a `/proc/cpuinfo` text.
pub fn describe(cpuinfo: &str) -> String {
    let field = |key: &str| {
        cpuinfo
            .lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == key))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let Some(name) = field("model name") else {
        return "unknown".into();
    };
    let flags = field("flags").unwrap_or_default();
    let simd: Vec<&str> =
        ["avx2", "fma", "avx512f"].into_iter().filter(|f| flags.split_whitespace().any(|g| g == *f)).collect();
    let id = |k: &str| field(k).unwrap_or_else(|| "?".into());
    format!(
        "{name} (family {}, model {}, stepping {}; {})",
        id("cpu family"),
        id("model"),
        id("stepping"),
        if simd.is_empty() { "no avx2".to_string() } else { simd.join(", ") }
    )
}
