//! Builds tests/cpp/binding_test.cpp, the test of the header-only C++ wrapper
//! (bindings/cpp/rsmt.hpp), with g++ (or `$CXX`) as C++17 and as C++20 with
//! `-Wall -Wextra -pedantic -Werror`, and once more as C++17 with `-fno-exceptions
//! -DRSMT_NO_EXCEPTIONS` (errors come back in `rsmt::Result`). Each program is linked with the
//! librsmt shared library that `cargo test` built (target/<profile>/deps, else
//! target/<profile>), run on tests/fixtures/tiny.rsmt, and must exit 0 with "N passed, 0 failed".
//! With `RSMT_VALGRIND=1` (CI) the C++17 program runs under valgrind and must report no errors
//! and no definite leaks. Without a C++ compiler the tests print SKIPPED and pass.
//! `unreal_rig_math_passes` builds tests/cpp/unreal_math_test.cpp the same way (C++17), the
//! engine-free half of the Unreal plugin (samples/unreal/Rsmt/Source/Rsmt/Public/RsmtRigMath.h).
//! `headers_survive_engine_macros` builds tests/cpp/engine_macros_test.cpp, which includes
//! rsmt.hpp and RsmtRigMath.h after tests/cpp/engine_macros.h defines the macros of Unreal
//! (`check`, `verify`, `ensure`, `TEXT`, `PI`, ...) and <windows.h> (`min`, `max`, `near`, `far`,
//! `ERROR`, `IN`, `OUT`, ...), as C++17 without exceptions (Unreal's mode) and as C++20.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::native::{self, lib_dir, output, root, rpath_args, valgrind_requested};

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

/// Compiles `source` into `exe` with `flags`, linked with librsmt in `lib`.
fn build(source: &str, exe: &Path, lib: &Path, flags: &[&str]) {
    let mut cmd = Command::new(cxx());
    cmd.args(flags)
        .args(["-Wall", "-Wextra", "-pedantic", "-Werror", "-g", "-O1"])
        .arg(format!("-I{}", root().join("include").display()))
        .arg(format!("-I{}", root().join("bindings/cpp").display()))
        .arg(format!(
            "-I{}",
            root()
                .join("samples/unreal/Rsmt/Source/Rsmt/Public")
                .display()
        ))
        .arg(root().join(source))
        .arg("-o")
        .arg(exe)
        .arg(format!("-L{}", lib.display()))
        .arg("-lrsmt")
        .args(rpath_args(lib));
    let (ok, text) = output(&mut cmd, "compiling");
    assert!(ok, "compiling {source} with {flags:?} failed:\n{text}");
}

fn build_and_run(name: &str, flags: &[&str], valgrind: bool) {
    build_and_run_source("tests/cpp/binding_test.cpp", name, flags, valgrind);
}

fn build_and_run_source(source: &str, name: &str, flags: &[&str], valgrind: bool) {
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
    build(source, &exe, &lib, flags);
    native::run_test_program(&exe, &format!("{source} ({flags:?})"), valgrind);
}

#[test]
fn unreal_rig_math_passes() {
    build_and_run_source(
        "tests/cpp/unreal_math_test.cpp",
        "unreal_math_test",
        &["-std=c++17"],
        false,
    );
}

#[test]
fn headers_survive_engine_macros() {
    let source = "tests/cpp/engine_macros_test.cpp";
    build_and_run_source(
        source,
        "engine_macros_unreal",
        &["-std=c++17", "-fno-exceptions", "-DRSMT_NO_EXCEPTIONS"],
        false,
    );
    build_and_run_source(source, "engine_macros_cxx20", &["-std=c++20"], false);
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
