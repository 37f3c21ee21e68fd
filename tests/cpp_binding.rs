//! Builds tests/cpp/binding_test.cpp, the test of the header-only C++ wrapper
//! (bindings/cpp/rsmt.hpp), with g++ (or `$CXX`) as C++17 and as C++20 with
//! `-Wall -Wextra -pedantic -Werror`, and once more as C++17 with `-fno-exceptions
//! -DRSMT_NO_EXCEPTIONS` (errors come back in `rsmt::Result`). Each program is linked with the
//! librsmt shared library that `cargo test` built (target/<profile>/deps, else
//! target/<profile>), run on tests/fixtures/tiny.rsmt, and must exit 0 with "N passed, 0 failed".
//! With `RSMT_VALGRIND=1` (CI) the C++17 program runs under valgrind and must report no errors
//! and no definite leaks. Without a C++ compiler the tests print SKIPPED and pass.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{lib_dir, output, root, valgrind_requested};

fn cxx() -> String {
    std::env::var("CXX").unwrap_or_else(|_| "g++".to_string())
}

fn have_cxx() -> bool {
    Command::new(cxx())
        .arg("--version")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

fn tmp() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cpp_binding");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Compiles the test into `exe` with `flags`, linked with librsmt in `lib`.
fn build(exe: &Path, lib: &Path, flags: &[&str]) {
    let mut cmd = Command::new(cxx());
    cmd.args(flags)
        .args(["-Wall", "-Wextra", "-pedantic", "-Werror", "-g", "-O1"])
        .arg(format!("-I{}", root().join("include").display()))
        .arg(format!("-I{}", root().join("bindings/cpp").display()))
        .arg(root().join("tests/cpp/binding_test.cpp"))
        .arg("-o")
        .arg(exe)
        .arg(format!("-L{}", lib.display()))
        .arg("-lrsmt")
        .arg(format!("-Wl,-rpath,{}", lib.display()));
    let (ok, text) = output(&mut cmd, "compiling");
    assert!(
        ok,
        "compiling tests/cpp/binding_test.cpp with {flags:?} failed:\n{text}"
    );
}

fn build_and_run(name: &str, flags: &[&str], valgrind: bool) {
    if !have_cxx() {
        eprintln!(
            "SKIPPED: no C++ compiler ({} --version failed); install g++ or set CXX",
            cxx()
        );
        return;
    }
    let Some(lib) = lib_dir() else {
        eprintln!("SKIPPED: no librsmt shared library next to the test binary");
        return;
    };
    let exe = tmp().join(name);
    build(&exe, &lib, flags);
    common::run_test_program(&exe, &format!("the C++ binding test ({flags:?})"), valgrind);
}

#[test]
fn cpp17_binding_passes() {
    let valgrind = valgrind_requested();
    build_and_run("binding_test_cxx17", &["-std=c++17"], valgrind);
}

#[test]
fn cpp20_binding_passes() {
    build_and_run("binding_test_cxx20", &["-std=c++20"], false);
}

#[test]
fn cpp17_no_exceptions_binding_passes() {
    build_and_run(
        "binding_test_cxx17_noexcept",
        &["-std=c++17", "-fno-exceptions", "-DRSMT_NO_EXCEPTIONS"],
        false,
    );
}
