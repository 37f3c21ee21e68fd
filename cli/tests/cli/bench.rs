//! `rsmt bench` on the tiny fixture in quick mode: the JSON has exactly the keys of the
//! performance contract (benches/RESULTS.md), the rsmt numbers are measured, the peer's are
//! left null, and a steady-state step allocates nothing in rsmt's own code. With a Python that
//! has the peer's packages (`RSMT_PYTHON`, or `.venv/bin/python`), the onnxruntime peer merges
//! its numbers and the ratios are computed from the raw ones.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_rsmt");
const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/tiny.rsmt");
const BATCHES: [&str; 4] = ["1", "16", "64", "256"];
const STEP_KEYS: [&str; 6] = [
    "rsmt_us_per_char",
    "rsmt_p90_us",
    "ort_us_per_char",
    "ratio_vs_ort",
    "gflops",
    "fraction_of_peak",
];

fn keys(v: &Value) -> BTreeSet<&str> {
    v.as_object()
        .unwrap_or_else(|| panic!("not an object: {v}"))
        .keys()
        .map(String::as_str)
        .collect()
}

fn set<'a>(k: &[&'a str]) -> BTreeSet<&'a str> {
    k.iter().copied().collect()
}

fn positive(v: &Value, what: &str) -> f64 {
    let x = v
        .as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"));
    assert!(x.is_finite() && x > 0.0, "{what} = {x}");
    x
}

fn check_shape(j: &Value) {
    assert_eq!(
        keys(j),
        set(&[
            "machine",
            "peak",
            "bundle",
            "step",
            "style_encode_ms",
            "set_target_us",
            "replan_batch64",
            "load_ms",
            "allocs_per_step"
        ])
    );
    assert_eq!(
        keys(&j["replan_batch64"]),
        set(&["replan_ms", "steady_ms", "ratio_vs_steady", "prepare_ms"])
    );
    for k in ["replan_ms", "steady_ms", "ratio_vs_steady", "prepare_ms"] {
        positive(&j["replan_batch64"][k], k);
    }
    assert_eq!(keys(&j["machine"]), set(&["cpu", "flags"]));
    assert_eq!(
        keys(&j["peak"]),
        set(&[
            "openblas_sgemm_gflops",
            "tract_matmul_gflops",
            "bandwidth_gbs"
        ])
    );
    assert_eq!(
        keys(&j["bundle"]),
        set(&["name", "flops_per_step", "weight_bytes_per_step"])
    );
    assert_eq!(keys(&j["step"]), set(&BATCHES));
    for b in BATCHES {
        assert_eq!(keys(&j["step"][b]), set(&STEP_KEYS), "step {b}");
    }
    assert_eq!(keys(&j["allocs_per_step"]), set(&["rsmt", "tract"]));
}

fn bench(out: &Path) -> Value {
    let o = Command::new(BIN)
        .args(["bench", "--bundle", FIXTURE, "--quick", "--quiet", "--json"])
        .arg(out)
        .output()
        .expect("runs the rsmt binary");
    assert!(
        o.status.success(),
        "rsmt bench failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&std::fs::read(out).unwrap()).expect("the bench writes JSON")
}

/// With compact weights the `bundle` entry names them and the drift from f32, and the step
/// reads about half the weight bytes.
#[test]
fn bench_with_compact_weights_reports_their_drift() {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bench-f16");
    std::fs::create_dir_all(&d).unwrap();
    let json = |extra: &[&str], name: &str| -> Value {
        let out = d.join(name);
        let o = Command::new(BIN)
            .args(["bench", "--bundle", FIXTURE, "--quick", "--quiet", "--json"])
            .arg(&out)
            .args(extra)
            .output()
            .expect("runs the rsmt binary");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&std::fs::read(out).unwrap()).unwrap()
    };
    let f32_run = json(&[], "f32.json");
    let f16_run = json(&["--weights", "f16"], "f16.json");
    assert_eq!(f16_run["bundle"]["weights"], "f16");
    let drift = f16_run["bundle"]["drift_cm"].as_f64().unwrap();
    assert!(drift > 0.0 && drift.is_finite(), "{drift}");
    let bytes = |j: &Value| j["bundle"]["weight_bytes_per_step"].as_f64().unwrap();
    let ratio = bytes(&f16_run) / bytes(&f32_run);
    assert!(
        (0.45..0.65).contains(&ratio),
        "f16 / f32 weight bytes {ratio}"
    );
}

/// A Python with the peer script's packages, if there is one.
fn peer_python() -> Option<PathBuf> {
    let p = std::env::var_os("RSMT_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python"));
    let ok = Command::new(&p)
        .args([
            "-c",
            "import numpy, onnxruntime, safetensors, threadpoolctl",
        ])
        .output()
        .is_ok_and(|o| o.status.success());
    ok.then_some(p)
}

#[test]
fn bench_json_has_exactly_the_contract_keys_and_merges_the_peer() {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bench");
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let out = d.join("tiny.json");
    let j = bench(&out);
    check_shape(&j);

    assert_eq!(j["bundle"]["name"], "tiny-random");
    let flops = positive(&j["bundle"]["flops_per_step"], "flops_per_step");
    positive(
        &j["bundle"]["weight_bytes_per_step"],
        "weight_bytes_per_step",
    );
    positive(&j["peak"]["tract_matmul_gflops"], "tract_matmul_gflops");
    positive(&j["peak"]["bandwidth_gbs"], "bandwidth_gbs");
    assert!(j["peak"]["openblas_sgemm_gflops"].is_null());
    for k in ["style_encode_ms", "set_target_us", "load_ms"] {
        positive(&j[k], k);
    }
    for b in BATCHES {
        let row = &j["step"][b];
        let us = positive(&row["rsmt_us_per_char"], "rsmt_us_per_char");
        assert!(positive(&row["rsmt_p90_us"], "rsmt_p90_us") >= us);
        let gf = positive(&row["gflops"], "gflops");
        assert!(
            (gf - flops / (us * 1e3)).abs() <= 1e-9 * gf.max(1.0),
            "gflops {gf} is not flops_per_step / rsmt_us_per_char"
        );
        for k in ["ort_us_per_char", "ratio_vs_ort", "fraction_of_peak"] {
            assert!(row[k].is_null(), "step {b} {k} is filled by the peer");
        }
    }
    // rsmt's own code allocates nothing in a steady-state step (docs/ARCHITECTURE.md §8).
    assert_eq!(j["allocs_per_step"]["rsmt"], 0);
    assert!(j["allocs_per_step"]["tract"].as_u64().is_some());

    let Some(py) = peer_python() else {
        eprintln!(
            "note: no Python with numpy, onnxruntime, safetensors and threadpoolctl \
             (RSMT_PYTHON or .venv/bin/python): the onnxruntime peer was not run"
        );
        return;
    };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../benches/onnxruntime_peer.py");
    let o = Command::new(py)
        .arg(script)
        .args(["--bundle", FIXTURE, "--quick", "--merge"])
        .arg(&out)
        .output()
        .expect("runs python");
    assert!(
        o.status.success(),
        "onnxruntime_peer.py failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let m: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    check_shape(&m);
    let peak = positive(&m["peak"]["openblas_sgemm_gflops"], "openblas_sgemm_gflops");
    for b in BATCHES {
        let (row, before) = (&m["step"][b], &j["step"][b]);
        assert_eq!(row["rsmt_us_per_char"], before["rsmt_us_per_char"]);
        let ort = positive(&row["ort_us_per_char"], "ort_us_per_char");
        let us = row["rsmt_us_per_char"].as_f64().unwrap();
        let ratio = positive(&row["ratio_vs_ort"], "ratio_vs_ort");
        assert!((ratio - us / ort).abs() <= 1e-9 * ratio);
        let frac = positive(&row["fraction_of_peak"], "fraction_of_peak");
        let gf = row["gflops"].as_f64().unwrap();
        assert!((frac - gf / peak).abs() <= 1e-9 * frac.max(1e-6));
    }
}

/// `--threads 3`: the JSON gets `threads`, characters per second of a batch job at batch 64 and
/// 256 on 1, 2 and 3 workers beside `step_batch`'s, the speed-ups over one worker and the part
/// counts; everything else is the contract above.
#[test]
fn bench_threads_reports_characters_per_second_per_worker_count() {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bench-threads");
    std::fs::create_dir_all(&d).unwrap();
    let out = d.join("threads.json");
    let o = Command::new(BIN)
        .args([
            "bench",
            "--bundle",
            FIXTURE,
            "--quick",
            "--quiet",
            "--threads",
            "3",
        ])
        .arg("--json")
        .arg(&out)
        .output()
        .expect("runs the rsmt binary");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut j: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let t = j
        .as_object_mut()
        .unwrap()
        .remove("threads")
        .expect("a threads entry");
    check_shape(&j);
    assert_eq!(keys(&t), set(&["max_workers", "clock", "batch"]));
    assert_eq!(
        (t["max_workers"].as_u64(), t["clock"].as_str()),
        (Some(3), Some("wall"))
    );
    assert_eq!(keys(&t["batch"]), set(&["64", "256"]));
    for (b, parts) in [("64", 2), ("256", 4)] {
        let row = &t["batch"][b];
        assert_eq!(
            keys(row),
            set(&[
                "parts",
                "step_batch_chars_per_s",
                "chars_per_s",
                "speedup_vs_1"
            ])
        );
        assert_eq!(row["parts"], parts, "batch {b}");
        positive(&row["step_batch_chars_per_s"], "step_batch_chars_per_s");
        assert_eq!(keys(&row["chars_per_s"]), set(&["1", "2", "3"]));
        let one = positive(&row["chars_per_s"]["1"], "chars_per_s 1");
        for w in ["1", "2", "3"] {
            let cps = positive(&row["chars_per_s"][w], "chars_per_s");
            let s = positive(&row["speedup_vs_1"][w], "speedup_vs_1");
            assert!((s - cps / one).abs() <= 1e-9 * s, "batch {b}, {w} workers");
        }
    }
}
