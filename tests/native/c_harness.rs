//! Builds the C harness (tests/c/harness.c, C11 against the committed include/rsmt.h) and the C
//! sample (samples/c/example.c) with the `cc` crate, links them with the cdylib that `cargo
//! test` built, runs them and asserts their exit status. With `RSMT_VALGRIND=1` (CI) the
//! harness runs under valgrind and must report no errors and no definite leaks
//! (tests/c/valgrind.supp lists the one suppressed false positive, inside tract).

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::native::{self, lib_dir, output, root, rpath_args, valgrind_requested};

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
    build_with(src, exe, lib, &[]);
}

/// [`build`] with extra compiler flags.
fn build_with(src: &Path, exe: &Path, lib: &Path, flags: &[&str]) {
    let mut cmd = compiler().to_command();
    cmd.args(["-std=c11", "-Wall", "-Wextra", "-pedantic", "-Werror", "-g"])
        .args(flags)
        .arg(format!("-I{}", root().join("include").display()))
        .arg(src)
        .arg("-o")
        .arg(exe)
        .arg(format!("-L{}", lib.display()))
        .arg("-lrsmt")
        .arg("-lm")
        .args(rpath_args(lib));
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
    native::run_test_program(&exe, "running the C harness", valgrind_requested());
}

/// Threads that step and then exit, a churning pool, and teardown (tests/c/threads.c): the
/// process must not abort when a thread that ran batches ends, and under valgrind nothing
/// leaks.
#[test]
fn c_threads_that_step_and_exit() {
    let Some(lib) = lib_dir() else {
        eprintln!("SKIPPED: no librsmt shared library next to the test binary");
        return;
    };
    let exe = tmp().join("threads");
    build_with(&root().join("tests/c/threads.c"), &exe, &lib, &["-pthread"]);
    native::run_test_program(&exe, "running tests/c/threads.c", valgrind_requested());
}

/// tests/c/threads.c built with AddressSanitizer (heap errors and leaks in what the program and
/// the library allocate through malloc). Skipped where the compiler has no ASan runtime.
#[test]
fn c_threads_under_address_sanitizer() {
    let Some(lib) = lib_dir() else {
        eprintln!("SKIPPED: no librsmt shared library next to the test binary");
        return;
    };
    let probe = tmp().join("asan_probe");
    let probe_src = tmp().join("asan_probe.c");
    std::fs::write(&probe_src, "int main(void) { return 0; }\n").unwrap();
    let mut cmd = compiler().to_command();
    cmd.args(["-fsanitize=address"])
        .arg(&probe_src)
        .arg("-o")
        .arg(&probe);
    if !output(&mut cmd, "probing for ASan").0 || !output(&mut Command::new(&probe), "ASan probe").0
    {
        eprintln!("SKIPPED: this C compiler cannot build AddressSanitizer programs");
        return;
    }
    let exe = tmp().join("threads_asan");
    build_with(
        &root().join("tests/c/threads.c"),
        &exe,
        &lib,
        &["-pthread", "-fsanitize=address", "-fno-omit-frame-pointer"],
    );
    let mut cmd = Command::new(&exe);
    cmd.arg(root().join("tests/fixtures/tiny.rsmt")).env(
        "ASAN_OPTIONS",
        "detect_leaks=1:abort_on_error=0:exitcode=23",
    );
    let (ok, text) = output(&mut cmd, "running tests/c/threads.c under ASan");
    println!("{text}");
    assert!(ok, "tests/c/threads.c under ASan failed:\n{text}");
    native::assert_all_passed(&text);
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
