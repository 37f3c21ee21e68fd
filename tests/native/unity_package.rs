//! The Unity package's layout (samples/unity/com.rsmt.transitions), without Unity: every asset
//! outside `~` folders has a `.meta` (and every `.meta` an asset, except the binding and the
//! libraries that stage-package.sh copies in), GUIDs are unique 32-hex strings, package.json
//! parses and names samples that exist, the asmdef allows unsafe code, and each plugin `.meta`
//! enables exactly the platform its folder is for.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn pkg() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/unity/com.rsmt.transitions")
}

/// Paths under the package, relative, skipping `~` folders.
fn walk(dir: &Path, rel: &str, out: &mut Vec<String>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        let r = if rel.is_empty() {
            name.clone()
        } else {
            format!("{rel}/{name}")
        };
        if name.ends_with('~') || name.starts_with('.') {
            continue;
        }
        out.push(r.clone());
        if e.file_type().unwrap().is_dir() {
            walk(&e.path(), &r, out);
        }
    }
}

/// Assets that stage-package.sh copies in (git-ignored): their `.meta` files are committed.
fn staged(asset: &str) -> bool {
    asset == "Runtime/Rsmt.cs"
        || (asset.starts_with("Runtime/Plugins/")
            && [".so", ".dll", ".dylib", ".a"]
                .iter()
                .any(|x| asset.ends_with(x)))
}

#[test]
fn every_asset_has_a_meta_with_a_unique_guid() {
    let mut all = Vec::new();
    walk(&pkg(), "", &mut all);
    let set: BTreeSet<&str> = all.iter().map(String::as_str).collect();
    let mut guids = BTreeSet::new();
    for p in &all {
        if let Some(asset) = p.strip_suffix(".meta") {
            assert!(
                set.contains(asset) || staged(asset),
                "{p} has no asset (and stage-package.sh does not copy one in)"
            );
            let text = std::fs::read_to_string(pkg().join(p)).unwrap();
            assert!(text.starts_with("fileFormatVersion: 2\n"), "{p}");
            let guid = text
                .lines()
                .find_map(|l| l.strip_prefix("guid: "))
                .unwrap_or_else(|| panic!("{p} has no guid"));
            assert!(
                guid.len() == 32 && guid.chars().all(|c| c.is_ascii_hexdigit()),
                "{p}: guid {guid:?}"
            );
            assert!(
                guids.insert(guid.to_string()),
                "{p}: guid {guid} is repeated"
            );
            let is_dir = pkg().join(asset).is_dir();
            assert_eq!(text.contains("folderAsset: yes"), is_dir, "{p}");
        } else {
            assert!(
                set.contains(format!("{p}.meta").as_str()),
                "{p} has no .meta"
            );
        }
    }
    for staged_meta in [
        "Runtime/Rsmt.cs.meta",
        "Runtime/Plugins/Linux/x86_64/librsmt.so.meta",
    ] {
        assert!(set.contains(staged_meta), "{staged_meta} missing");
    }
}

#[test]
fn manifest_and_assembly() {
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(pkg().join("package.json")).unwrap())
            .unwrap();
    assert_eq!(m["name"], "com.rsmt.transitions");
    assert!(m["version"].as_str().unwrap().split('.').count() == 3);
    assert!(
        m["unity"].as_str().unwrap() >= "2021.2",
        "Span<T> needs 2021.2+"
    );
    let samples = m["samples"].as_array().unwrap();
    assert!(!samples.is_empty());
    for s in samples {
        let p = pkg().join(s["path"].as_str().unwrap());
        assert!(p.is_dir(), "sample {} missing", p.display());
    }
    let a: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(pkg().join("Runtime/Rsmt.Transitions.asmdef")).unwrap(),
    )
    .unwrap();
    assert_eq!(a["allowUnsafeCode"], true);
    assert_eq!(a["name"], "Rsmt.Transitions");
}

#[test]
fn each_plugin_meta_enables_its_platform_only() {
    // (folder, the one enabled target line, targets that must stay off)
    let cases = [
        (
            "Linux/x86_64/librsmt.so",
            "Standalone: Linux64",
            "OS: Linux",
        ),
        (
            "Windows/x86_64/rsmt.dll",
            "Standalone: Win64",
            "OS: Windows",
        ),
        ("macOS/librsmt.dylib", "Standalone: OSXUniversal", "OS: OSX"),
        ("iOS/librsmt.a", "iPhone: iOS", ""),
        ("Android/arm64-v8a/librsmt.so", "Android: Android", ""),
    ];
    for (file, target, editor_os) in cases {
        let p = pkg().join(format!("Runtime/Plugins/{file}.meta"));
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains("PluginImporter:"), "{file}");
        // Each "- first: <target>" block: enabled 1 only for this folder's target (and the
        // editor on the desktop platforms).
        for block in text.split("  - first:\n").skip(1) {
            let head = block.lines().next().unwrap().trim();
            let enabled = block.contains("enabled: 1");
            let want = head == target || (head == "Editor: Editor" && !editor_os.is_empty());
            assert_eq!(enabled, want, "{file}: block {head:?}");
            if head == "Editor: Editor" && !editor_os.is_empty() {
                assert!(block.contains(editor_os), "{file}: editor OS");
            }
        }
    }
}
