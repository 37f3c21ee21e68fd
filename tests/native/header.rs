//! The committed C header: it must equal what build.rs generates from src/ffi/, compile cleanly
//! as C11 and C++17, and agree with the library's ABI (sizes, numbers) in a real C program.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::native::{self, lib_dir, root, rpath_args};

const GENERATED: &str = env!("RSMT_GENERATED_HEADER");

#[test]
fn committed_header_is_up_to_date() {
    let committed_path = root().join("include/rsmt.h");
    let fresh = std::fs::read_to_string(GENERATED).expect("build.rs writes $OUT_DIR/rsmt.h");
    assert!(
        !fresh.starts_with("#error"),
        "cbindgen failed in build.rs: {fresh}"
    );
    // ASCII only: some compilers (MSVC on a legacy code page) choke on UTF-8 in headers.
    if let Some((n, line)) = fresh.lines().enumerate().find(|(_, l)| !l.is_ascii()) {
        panic!(
            "the header has non-ASCII text at line {}: {line:?} (fix the doc comment in src/ffi/)",
            n + 1
        );
    }
    let committed = std::fs::read_to_string(&committed_path).unwrap_or_default();
    if committed != fresh {
        let first = committed
            .lines()
            .zip(fresh.lines())
            .position(|(a, b)| a != b)
            .unwrap_or_else(|| committed.lines().count().min(fresh.lines().count()));
        panic!(
            "include/rsmt.h is out of date with src/ffi/ (first difference at line {}).\n\
             Regenerate it with:  RSMT_WRITE_HEADER=1 cargo build\n\
             and commit the result.",
            first + 1
        );
    }
}

fn compiler(cpp: bool) -> cc::Tool {
    let target = env!("RSMT_TARGET");
    cc::Build::new()
        .cpp(cpp)
        .target(target)
        .host(target)
        .opt_level(0)
        .cargo_metadata(false)
        .warnings(false)
        .get_compiler()
}

fn tmp() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
}

#[track_caller]
fn run(cmd: &mut Command, what: &str) -> String {
    let (ok, text) = native::output(cmd, what);
    assert!(ok, "{what} failed:\n{text}");
    text
}

const USES: &str = r#"
#include "rsmt.h"
int rsmt_header_uses(void);
int rsmt_header_uses(void) {
    rsmt_model model = 0;
    rsmt_model_info info;
    rsmt_status s;
    size_t needed = 0;
    char buf[8];
    info.struct_size = (uint32_t)sizeof info;
    s = rsmt_get_model_info(model, &info);
    s = rsmt_get_model_joint_name(model, 0, buf, sizeof buf, &needed);
    s = rsmt_last_error(buf, sizeof buf, &needed);
    return (int)s + (int)RSMT_STATUS_OK + (int)(RSMT_ABI_VERSION >> 16) + (rsmt_status_string(s) != NULL);
}
"#;

#[test]
fn header_compiles_as_c11_and_cpp17() {
    let dir = tmp().join("header_compile");
    std::fs::create_dir_all(&dir).unwrap();
    for (cpp, std_flag, file) in [
        (false, "-std=c11", "uses.c"),
        (true, "-std=c++17", "uses.cpp"),
    ] {
        let src = dir.join(file);
        std::fs::write(&src, USES).unwrap();
        let tool = compiler(cpp);
        let mut cmd = tool.to_command();
        cmd.args([
            std_flag,
            "-Wall",
            "-Wextra",
            "-pedantic",
            "-Werror",
            "-fsyntax-only",
        ])
        .arg(format!(
            "-I{}",
            Path::new(GENERATED).parent().unwrap().display()
        ))
        .arg(&src);
        run(&mut cmd, &format!("compiling the header as {std_flag}"));
    }
}

/// A C program built against the header and linked with the cdylib checks the layouts and
/// numbers the header promises against what the library does.
#[test]
fn c_program_agrees_with_the_library() {
    let Some(lib_dir) = lib_dir() else {
        eprintln!("SKIPPED: no librsmt shared library next to this test binary");
        return;
    };
    let fixture = root().join("tests/fixtures/tiny.rsmt");
    let src = format!(
        r#"
#include <stdio.h>
#include <string.h>
#include "rsmt.h"
#define CHECK(c) do {{ if (!(c)) {{ printf("FAILED line %d: %s\n", __LINE__, #c); return 1; }} }} while (0)
int main(void) {{
    rsmt_model m = 0;
    rsmt_model_info info;
    size_t needed = 0;
    char buf[256];
    rsmt_status s;
    CHECK(sizeof(rsmt_status) == 4);
    CHECK(sizeof(rsmt_model) == 8);
    CHECK(rsmt_abi_version() == RSMT_ABI_VERSION);
    CHECK(RSMT_STATUS_OK == 0 && RSMT_STATUS_NULL_ARGUMENT == 100 && RSMT_STATUS_PANIC == 900);
    CHECK(strcmp(rsmt_status_string(RSMT_STATUS_OK), "ok") == 0);
    CHECK(rsmt_load_model(NULL, &m) == RSMT_STATUS_NULL_ARGUMENT && m == 0);
    CHECK(rsmt_last_error(NULL, 0, &needed) == RSMT_STATUS_BUFFER_TOO_SMALL && needed > 1);
    CHECK(rsmt_last_error(buf, sizeof buf, &needed) == RSMT_STATUS_OK);
    CHECK(strstr(buf, "path") != NULL);
    CHECK(rsmt_destroy_model(0) == RSMT_STATUS_OK);
    if ({have_fixture}) {{
        s = rsmt_load_model("{fixture}", &m);
        if (s != RSMT_STATUS_OK) {{ rsmt_last_error(buf, sizeof buf, &needed); printf("load: %s\n", buf); return 1; }}
        memset(&info, 0, sizeof info);
        info.struct_size = (uint32_t)sizeof info;
        CHECK(rsmt_get_model_info(m, &info) == RSMT_STATUS_OK);
        CHECK(info.pose_floats == 10 + 4 * info.joint_count && info.fps > 0.0f);
        CHECK(info.struct_size == sizeof info);
        CHECK(rsmt_get_model_joint_name(m, 0, buf, sizeof buf, &needed) == RSMT_STATUS_OK);
        CHECK(needed == strlen(buf) + 1);
        CHECK(rsmt_destroy_model(m) == RSMT_STATUS_OK);
        CHECK(rsmt_get_model_info(m, &info) == RSMT_STATUS_STALE_HANDLE);
    }}
    CHECK(rsmt_destroy_all() == RSMT_STATUS_OK);
    printf("c abi check passed\n");
    return 0;
}}
"#,
        have_fixture = fixture.is_file() as i32,
        fixture = fixture.display()
    );
    let dir = tmp().join("header_abi");
    std::fs::create_dir_all(&dir).unwrap();
    let c = dir.join("abi.c");
    std::fs::write(&c, src).unwrap();
    let exe = dir.join("abi");
    let mut cmd = compiler(false).to_command();
    cmd.args(["-std=c11", "-Wall", "-Wextra", "-pedantic", "-Werror"])
        .arg(format!(
            "-I{}",
            Path::new(GENERATED).parent().unwrap().display()
        ))
        .arg(&c)
        .arg("-o")
        .arg(&exe)
        .arg(format!("-L{}", lib_dir.display()))
        .arg("-lrsmt")
        .args(rpath_args(&lib_dir));
    run(&mut cmd, "building the C ABI check");
    let out = run(&mut Command::new(&exe), "running the C ABI check");
    assert!(out.contains("c abi check passed"), "{out}");
}
