//! The engine samples' staging scripts (samples/unreal/stage-plugin.sh,
//! samples/unity/stage-package.sh, their helpers in samples/native-libs.sh) run on stand-in build
//! outputs (CARGO_TARGET_DIR) into a scratch plugin or package (RSMT_PLUGIN_DIR,
//! RSMT_PACKAGE_DIR), with recording stand-ins for the macOS tools (lipo, install_name_tool,
//! codesign) first on PATH:
//! * Unreal, Linux: a librsmt.so without a SONAME is refused with the build flag that gives one
//!   (unless patchelf is installed), is given one by patchelf, and one with SONAME librsmt.so is
//!   staged as it is (objdump reads the staged copy).
//! * Unreal, macOS: the two Apple builds become one universal dylib, whose install name is set to
//!   @rpath/librsmt.dylib and which is signed again.
//! * Unity, macOS: the universal dylib is staged; a single-architecture target/release dylib is
//!   not (the .meta says AnyCPU) and the script fails saying how to build both.
#![cfg(unix)]

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::native::{output, root};

/// A scratch directory for one case, emptied first.
fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("engine_staging")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(path: &Path, text: &str) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, text).unwrap();
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Stand-ins for `tools` in `dir/bin`: each appends its arguments to `dir/calls.log`; lipo
/// also writes its -output file.
fn fake_tools(dir: &Path, tools: &[&str]) -> PathBuf {
    let bin = dir.join("bin");
    for tool in tools {
        let script = format!(
            "#!/bin/sh\necho \"{tool} $*\" >> '{log}'\n\
             if [ {tool} = lipo ]; then while [ $# -gt 0 ]; do \
             if [ \"$1\" = -output ]; then echo universal > \"$2\"; fi; shift; done; fi\n",
            log = dir.join("calls.log").display()
        );
        let p = bin.join(tool);
        write(&p, &script);
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    bin
}

/// CARGO_TARGET_DIR `d/target` and `var` (where the script writes) `d/out`.
fn dirs(d: &Path, var: &'static str, out: &str) -> [(&'static str, PathBuf); 2] {
    [("CARGO_TARGET_DIR", d.join("target")), (var, d.join(out))]
}

/// Runs a staging script; returns whether it succeeded and what it printed.
fn stage(script: &str, env: &[(&str, PathBuf)], bin: Option<&Path>) -> (bool, String) {
    let mut cmd = Command::new("bash");
    cmd.arg(root().join(script));
    for (k, v) in env {
        cmd.env(k, v);
    }
    if let Some(bin) = bin {
        let path = std::env::var("PATH").unwrap_or_default();
        cmd.env("PATH", format!("{}:{path}", bin.display()));
    }
    output(&mut cmd, script)
}

/// A shared library built from an empty C file, with `soname` if given; false without a C
/// compiler.
fn shared_lib(out: &Path, soname: Option<&str>) -> bool {
    let c = out.with_extension("c");
    write(&c, "int rsmt_stand_in(void) { return 1; }\n");
    let mut cmd = Command::new("cc");
    cmd.args(["-shared", "-fPIC", "-o"]).arg(out).arg(&c);
    if let Some(name) = soname {
        cmd.arg(format!("-Wl,-soname,{name}"));
    }
    cmd.output().map(|o| o.status.success()).unwrap_or(false)
}

fn soname(lib: &Path) -> String {
    let (ok, text) = output(Command::new("objdump").arg("-p").arg(lib), "objdump");
    assert!(ok, "{text}");
    text.lines()
        .find_map(|l| l.trim().strip_prefix("SONAME"))
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

fn have(tool: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

#[test]
fn unreal_linux_library_gets_its_soname() {
    if !have("cc") || !have("objdump") {
        eprintln!("SKIPPED: needs cc and objdump");
        return;
    }
    let plugin_lib = "Binaries/ThirdParty/RsmtLibrary/Linux/librsmt.so";
    // Without a SONAME and without patchelf: refused, with the flag that gives one.
    let d = scratch("unreal_linux_plain");
    assert!(shared_lib(&d.join("target/release/librsmt.so"), None));
    let env = dirs(&d, "RSMT_PLUGIN_DIR", "plugin");
    if !have("patchelf") {
        let (ok, text) = stage("samples/unreal/stage-plugin.sh", &env, None);
        assert!(!ok, "staged a library without a SONAME:\n{text}");
        assert!(text.contains("-Wl,-soname,librsmt.so"), "{text}");
    }
    // patchelf (a stand-in here) gives it one.
    let bin = fake_tools(&d, &["patchelf"]);
    let (ok, text) = stage("samples/unreal/stage-plugin.sh", &env, Some(&bin));
    assert!(ok, "{text}");
    let calls = read(&d.join("calls.log"));
    let want = format!(
        "patchelf --set-soname librsmt.so {}",
        d.join("plugin").join(plugin_lib).display()
    );
    assert!(calls.contains(&want), "{calls}");
    // With a SONAME: staged as it is, and the headers with it.
    let d = scratch("unreal_linux_soname");
    assert!(shared_lib(
        &d.join("target/release/librsmt.so"),
        Some("librsmt.so")
    ));
    let env = dirs(&d, "RSMT_PLUGIN_DIR", "plugin");
    let (ok, text) = stage("samples/unreal/stage-plugin.sh", &env, None);
    assert!(ok, "{text}");
    assert_eq!(soname(&d.join("plugin").join(plugin_lib)), "librsmt.so");
    let inc = d.join("plugin/Source/ThirdParty/RsmtLibrary/include");
    assert!(inc.join("rsmt.h").is_file() && inc.join("rsmt.hpp").is_file());
}

/// The two Apple builds, stand-ins.
fn apple_builds(d: &Path) {
    for arch in ["x86_64", "aarch64"] {
        write(
            &d.join(format!("target/{arch}-apple-darwin/release/librsmt.dylib")),
            arch,
        );
    }
}

#[test]
fn unreal_mac_library_is_universal_with_an_rpath_install_name() {
    let d = scratch("unreal_mac");
    apple_builds(&d);
    let bin = fake_tools(&d, &["lipo", "install_name_tool", "codesign"]);
    let env = dirs(&d, "RSMT_PLUGIN_DIR", "plugin");
    let (ok, text) = stage("samples/unreal/stage-plugin.sh", &env, Some(&bin));
    assert!(ok, "{text}");
    let staged = d.join("plugin/Binaries/ThirdParty/RsmtLibrary/Mac/librsmt.dylib");
    assert_eq!(read(&staged).trim(), "universal");
    let calls = read(&d.join("calls.log"));
    let t = d.join("target");
    let lipo = format!(
        "lipo -create {} {} -output {}",
        t.join("x86_64-apple-darwin/release/librsmt.dylib")
            .display(),
        t.join("aarch64-apple-darwin/release/librsmt.dylib")
            .display(),
        staged.display()
    );
    let id = format!(
        "install_name_tool -id @rpath/librsmt.dylib {}",
        staged.display()
    );
    let sign = format!("codesign --force --sign - {}", staged.display());
    let lines: Vec<&str> = calls.lines().collect();
    assert_eq!(
        lines,
        [lipo.as_str(), id.as_str(), sign.as_str()],
        "{calls}"
    );
}

#[test]
fn unity_mac_library_is_universal_or_not_staged() {
    let d = scratch("unity_mac");
    apple_builds(&d);
    let bin = fake_tools(&d, &["lipo"]);
    let env = dirs(&d, "RSMT_PACKAGE_DIR", "pkg");
    let (ok, text) = stage("samples/unity/stage-package.sh", &env, Some(&bin));
    assert!(ok, "{text}");
    let staged = d.join("pkg/Runtime/Plugins/macOS/librsmt.dylib");
    assert_eq!(read(&staged).trim(), "universal");
    assert!(read(&d.join("calls.log")).starts_with("lipo -create "));
    assert!(d.join("pkg/Runtime/Rsmt.cs").is_file());
    // The .meta it is staged under says AnyCPU: Intel and Apple silicon both.
    let meta = read(
        &root().join("samples/unity/com.rsmt.transitions/Runtime/Plugins/macOS/librsmt.dylib.meta"),
    );
    assert!(meta.contains("Standalone: OSXUniversal") && meta.contains("CPU: AnyCPU"));

    // One architecture only: not staged, and the script says how to build both.
    let d = scratch("unity_mac_single");
    write(&d.join("target/release/librsmt.dylib"), "arm64 only");
    write(&d.join("target/release/librsmt.so"), "linux");
    let env = dirs(&d, "RSMT_PACKAGE_DIR", "pkg");
    let (ok, text) = stage("samples/unity/stage-package.sh", &env, None);
    assert!(!ok, "{text}");
    assert!(
        text.contains("x86_64-apple-darwin") && text.contains("aarch64-apple-darwin"),
        "{text}"
    );
    assert!(!d.join("pkg/Runtime/Plugins/macOS/librsmt.dylib").exists());
    assert!(
        d.join("pkg/Runtime/Plugins/Linux/x86_64/librsmt.so")
            .is_file(),
        "the others are staged"
    );
}
