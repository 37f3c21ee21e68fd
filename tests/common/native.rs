//! Helpers of the tests that build and run native programs against the cdylib (tests/native:
//! the C harness, the header, the C++ and C# bindings, the engine packages' scripts).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The directory of the cdylib: `cargo test` leaves it in deps/ (next to this test binary);
/// `cargo build` copies it up one level.
pub fn lib_dir() -> Option<PathBuf> {
    let exe_dir = std::env::current_exe().ok()?.parent()?.to_path_buf();
    [exe_dir.clone(), exe_dir.parent()?.to_path_buf()]
        .into_iter()
        .find(|d| d.join("librsmt.so").is_file() || d.join("librsmt.dylib").is_file())
}

/// Linker flags that make a test program load librsmt from `lib` and nowhere else. The rpath is
/// written as DT_RPATH on Linux (`--disable-new-dtags`), which the loader consults before
/// LD_LIBRARY_PATH: cargo puts target/debug ahead of deps/ there, and a library left in
/// target/debug by an older `cargo build` must not shadow the one this test run built.
pub fn rpath_args(lib: &Path) -> Vec<String> {
    let mut args = vec![format!("-Wl,-rpath,{}", lib.display())];
    if cfg!(target_os = "linux") {
        args.push("-Wl,--disable-new-dtags".into());
    }
    args
}

/// Runs `cmd`; returns whether it succeeded and its stdout followed by its stderr.
#[track_caller]
pub fn output(cmd: &mut Command, what: &str) -> (bool, String) {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot run {cmd:?}: {e}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

/// Whether CI asked for the native programs to run under valgrind (`RSMT_VALGRIND=1`).
pub fn valgrind_requested() -> bool {
    std::env::var("RSMT_VALGRIND").as_deref() == Ok("1")
}

/// `exe` under valgrind's memcheck: any error or definite leak fails the run. The suppression
/// file lists the one false positive, inside tract's graph optimiser.
pub fn valgrind(exe: &Path) -> Command {
    let mut c = Command::new("valgrind");
    c.args([
        "--leak-check=full",
        "--errors-for-leak-kinds=definite",
        "--error-exitcode=1",
    ])
    .arg(format!(
        "--suppressions={}",
        root().join("tests/c/valgrind.supp").display()
    ))
    .arg(exe);
    c
}

/// Asserts that a test program printed "N passed, 0 failed".
#[track_caller]
pub fn assert_all_passed(text: &str) {
    let summary = text
        .lines()
        .find(|l| l.ends_with(" failed") && l.contains(" passed, "))
        .unwrap_or_else(|| panic!("no 'N passed, M failed' line:\n{text}"));
    assert!(summary.ends_with(" 0 failed"), "{summary}");
}

/// Runs a native test program on the fixture bundle (under valgrind when `valgrind`), and
/// asserts it exited 0, printed "N passed, 0 failed" and, under valgrind, reported no errors.
#[track_caller]
pub fn run_test_program(exe: &Path, what: &str, valgrind: bool) -> String {
    let mut cmd = if valgrind {
        self::valgrind(exe)
    } else {
        Command::new(exe)
    };
    cmd.arg(root().join("tests/fixtures/tiny.rsmt"));
    let (ok, text) = output(&mut cmd, what);
    println!("{text}");
    assert!(ok, "{what} failed:\n{text}");
    assert_all_passed(&text);
    if valgrind {
        assert!(
            text.contains("ERROR SUMMARY: 0 errors"),
            "valgrind reported errors:\n{text}"
        );
    }
    text
}
