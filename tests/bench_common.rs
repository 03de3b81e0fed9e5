//! The benchmarks' shared helpers, tested here: a `harness = false` bench
//! target runs its `main`, not its tests.

#[path = "../benches/common/mod.rs"]
mod common;

#[test]
fn this_host_is_described_with_its_family_and_model() {
    let d = common::cpu_description();
    // On Linux /proc/cpuinfo is there; elsewhere the helper says so.
    if std::path::Path::new("/proc/cpuinfo").exists() && d != "unknown" {
        assert!(d.contains("family ") && d.contains("model "), "{d}");
    }
}

#[test]
fn a_zen3_host_is_told_from_a_zen4_one() {
    let zen3 = "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 1\nmodel name\t: AMD EPYC\nstepping\t: 1\nflags\t\t: fpu sse avx avx2 fma\n";
    assert_eq!(common::describe(zen3), "AMD EPYC (family 25, model 1, stepping 1; avx2, fma)");
    let zen4 = zen3.replace("model\t\t: 1\n", "model\t\t: 17\n").replace("fma\n", "fma avx512f\n");
    assert_eq!(common::describe(&zen4), "AMD EPYC (family 25, model 17, stepping 1; avx2, fma, avx512f)");
}

#[test]
fn a_text_without_a_model_name_is_unknown() {
    assert_eq!(common::describe("processor\t: 0\n"), "unknown");
}
