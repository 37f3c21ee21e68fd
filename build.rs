//! Build script:
//! 1. generates the C header from src/ffi/ with cbindgen, always into `$OUT_DIR/rsmt.h`
//!    (`RSMT_GENERATED_HEADER`), and into the committed `include/rsmt.h` only when
//!    `RSMT_WRITE_HEADER=1` (tests/native/header.rs fails when the two differ);
//! 2. picks the bundle `rsmt_load_default_model` embeds: `models/default.rsmt`, else the tiny
//!    test fixture `tests/fixtures/tiny.rsmt`, else none (`RSMT_DEFAULT_BUNDLE`, cfg
//!    `rsmt_default_bundle`);
//! 3. names the shared library after itself (SONAME / install name).

use std::env;
use std::fs;
use std::path::{Path, PathBuf};

fn main() {
    let root =
        PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let out_dir = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    println!("cargo::rustc-check-cfg=cfg(rsmt_default_bundle)");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=cbindgen.toml");
    println!("cargo:rerun-if-changed=src/ffi");
    println!("cargo:rerun-if-env-changed=RSMT_WRITE_HEADER");
    // tests/native/header.rs builds C with the `cc` crate, which needs the target at test time.
    println!(
        "cargo:rustc-env=RSMT_TARGET={}",
        env::var("TARGET").unwrap_or_default()
    );
    default_bundle(&root);
    header(&root, &out_dir);
    install_name();
}

/// The shared library's own name, so that a host finds it by that name wherever it is staged:
/// the Linux SONAME `librsmt.so`, and on Apple targets the install name
/// `@rpath/librsmt.dylib` (not rustc's absolute target/ path, which a weak-linked host would
/// fail to resolve on another machine).
fn install_name() {
    match env::var("CARGO_CFG_TARGET_OS").as_deref() {
        Ok("linux") | Ok("android") => {
            println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,librsmt.so")
        }
        Ok("macos") | Ok("ios") => {
            println!("cargo:rustc-cdylib-link-arg=-Wl,-install_name,@rpath/librsmt.dylib")
        }
        _ => {}
    }
}

fn default_bundle(root: &Path) {
    const CANDIDATES: [&str; 2] = ["models/default.rsmt", "tests/fixtures/tiny.rsmt"];
    let mut chosen = None;
    for rel in CANDIDATES {
        let p = root.join(rel);
        if p.is_file() {
            println!("cargo:rerun-if-changed={rel}");
            chosen = Some((rel, p));
            break;
        }
        // Watch the folder so that the file appearing triggers a rebuild (a missing path
        // would make cargo rerun this script on every build).
        if let Some(parent) = Path::new(rel).parent()
            && root.join(parent).is_dir()
        {
            println!("cargo:rerun-if-changed={}", parent.display());
        }
    }
    if env::var_os("CARGO_FEATURE_EMBED_DEFAULT_MODEL").is_none() {
        return;
    }
    if let Some((rel, path)) = chosen {
        println!("cargo:rustc-env=RSMT_DEFAULT_BUNDLE={}", path.display());
        println!("cargo:rustc-env=RSMT_DEFAULT_BUNDLE_SOURCE={rel}");
        println!("cargo:rustc-cfg=rsmt_default_bundle");
        if rel != CANDIDATES[0] && env::var("PROFILE").as_deref() == Ok("release") {
            println!(
                "cargo:warning=embedding {rel} as the default model (models/default.rsmt is missing): \
                 a tiny random test model, not for shipping"
            );
        }
    } else if env::var("PROFILE").as_deref() == Ok("release") {
        println!("cargo:warning=no default model embedded: rsmt_load_default_model will fail");
    }
}

fn header(root: &Path, out_dir: &Path) {
    let generated = out_dir.join("rsmt.h");
    println!(
        "cargo:rustc-env=RSMT_GENERATED_HEADER={}",
        generated.display()
    );
    let result = (|| -> Result<cbindgen::Bindings, String> {
        let mut config = cbindgen::Config::from_file(root.join("cbindgen.toml"))
            .map_err(|e| format!("reading cbindgen.toml: {e}"))?;
        for name in ffi_type_names(&root.join("src/ffi")) {
            let c_name = snake_case(&name);
            config.export.rename.entry(name).or_insert(c_name);
        }
        cbindgen::Builder::new()
            .with_config(config)
            .with_src(root.join("src/ffi/mod.rs"))
            .generate()
            .map_err(|e| e.to_string())
    })();
    match result {
        Ok(bindings) => {
            bindings.write_to_file(&generated);
            if env::var("RSMT_WRITE_HEADER").as_deref() == Ok("1") {
                bindings.write_to_file(root.join("include/rsmt.h"));
            }
        }
        Err(e) => {
            // Keep the crate building (rustc reports the real error, if any, better); the
            // header test fails on this placeholder.
            println!("cargo:warning=cbindgen could not generate the header: {e}");
            let _ = fs::write(
                &generated,
                format!("#error \"cbindgen failed: {}\"\n", e.replace('"', "'")),
            );
        }
    }
}

/// Every `pub struct|enum|type|union Rsmt…` declared under `dir`.
fn ffi_type_names(dir: &Path) -> Vec<String> {
    let mut names = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let Ok(text) = fs::read_to_string(&p) else {
                    continue;
                };
                for line in text.lines() {
                    let line = line.trim_start();
                    for kw in ["pub struct ", "pub enum ", "pub type ", "pub union "] {
                        if let Some(rest) = line.strip_prefix(kw) {
                            let ident: String = rest
                                .chars()
                                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                                .collect();
                            if ident.starts_with("Rsmt") && ident.len() > 4 {
                                names.push(ident);
                            }
                        }
                    }
                }
            }
        }
    }
    names.sort();
    names.dedup();
    names
}

/// `RsmtModelInfo` -> `rsmt_model_info`.
fn snake_case(s: &str) -> String {
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}
