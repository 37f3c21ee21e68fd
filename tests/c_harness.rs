//! Builds the C harness (tests/c/harness.c, C11 against the committed include/rsmt.h) and the C
//! sample (samples/c/example.c) with the `cc` crate, links them with the cdylib that `cargo
//! test` built, runs them and asserts their exit status. With `RSMT_VALGRIND=1` (CI) the
//! harness runs under valgrind and must report no errors and no definite leaks
//! (tests/c/valgrind.supp lists the one suppressed false positive, inside tract).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{lib_dir, output, root, valgrind_requested};

fn compiler() -> cc::Tool {
    let target = env!("RSMT_TARGET");
    cc::Build::new()
        .target(target)
        .host(target)
        .opt_level(1)
        .cargo_metadata(false)
        .warnings(false)
        .get_compiler()
}

/// Compiles `src` into `exe`, linked with librsmt in `lib`.
fn build(src: &Path, exe: &Path, lib: &Path) {
    let mut cmd = compiler().to_command();
    cmd.args(["-std=c11", "-Wall", "-Wextra", "-pedantic", "-Werror", "-g"])
        .arg(format!("-I{}", root().join("include").display()))
        .arg(src)
        .arg("-o")
        .arg(exe)
        .arg(format!("-L{}", lib.display()))
        .arg("-lrsmt")
        .arg("-lm")
        .arg(format!("-Wl,-rpath,{}", lib.display()));
    let (ok, text) = output(&mut cmd, "compiling");
    assert!(ok, "compiling {} failed:\n{text}", src.display());
}

fn tmp() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("c_harness");
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn c_harness_passes() {
    let Some(lib) = lib_dir() else {
        eprintln!("SKIPPED: no librsmt shared library next to the test binary");
        return;
    };
    let exe = tmp().join("harness");
    build(&root().join("tests/c/harness.c"), &exe, &lib);
    common::run_test_program(&exe, "running the C harness", valgrind_requested());
}

#[test]
fn c_sample_builds_and_runs() {
    let Some(lib) = lib_dir() else {
        eprintln!("SKIPPED: no librsmt shared library next to the test binary");
        return;
    };
    let exe = tmp().join("example");
    build(&root().join("samples/c/example.c"), &exe, &lib);
    let (ok, text) = output(&mut Command::new(&exe), "running the C sample");
    // A build without an embedded model reports that and fails; this build embeds one.
    assert!(ok, "samples/c/example.c failed:\n{text}");
    assert!(text.contains("arrived after"), "{text}");
}
