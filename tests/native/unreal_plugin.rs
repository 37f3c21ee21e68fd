//! The Unreal plugin's sources (samples/unreal/Rsmt) read as text, for what can be checked
//! without Unreal's toolchain: every module of the .uplugin has its Build.cs; a source that uses
//! one of a list of engine symbols includes the header that declares it (builds without shared
//! PCHs need that); a Build.cs lists the module of each engine header its sources include, from
//! a list; and the fixes of issue 23 stay in place (the mesh's transform relative to the actor,
//! the mesh ticking after the component, the settings' category, the model loaded off the game
//! thread). A text check, not a build: it says nothing about the engine API itself.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn plugin() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/unreal/Rsmt")
}

/// Every file under `dir` ending in one of `exts`, relative to the plugin, with its text.
fn sources(dir: &Path, exts: &[&str], out: &mut BTreeMap<String, String>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            sources(&p, exts, out);
        } else if exts.iter().any(|x| p.to_string_lossy().ends_with(x)) {
            let rel = p
                .strip_prefix(plugin())
                .unwrap()
                .to_string_lossy()
                .into_owned();
            out.insert(rel, std::fs::read_to_string(&p).unwrap());
        }
    }
}

fn all(exts: &[&str]) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    sources(&plugin().join("Source"), exts, &mut out);
    out
}

/// The text without `//` comments.
fn code(text: &str) -> String {
    text.lines()
        .map(|l| l.split("//").next().unwrap())
        .collect::<Vec<_>>()
        .join("\n")
}

fn includes(text: &str, header: &str) -> bool {
    text.contains(&format!("#include \"{header}\""))
}

/// The module (Source/<Module>/...) a source belongs to.
fn module_of(rel: &str) -> &str {
    rel.split('/').nth(1).unwrap()
}

#[test]
fn modules_have_build_files() {
    let uplugin: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(plugin().join("Rsmt.uplugin")).unwrap())
            .unwrap();
    for m in uplugin["Modules"].as_array().unwrap() {
        let name = m["Name"].as_str().unwrap();
        let build = plugin().join(format!("Source/{name}/{name}.Build.cs"));
        let text = std::fs::read_to_string(&build).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(
            text.contains(&format!("class {name} : ModuleRules")),
            "{name}"
        );
    }
}

#[test]
fn sources_include_what_they_use() {
    // (what a source uses, the header that declares it)
    let uses = [
        ("GetWorld()->", "Engine/World.h"),
        ("FScopeLock", "Misc/ScopeLock.h"),
        ("FPaths::", "Misc/Paths.h"),
        ("Async(EAsyncExecution", "Async/Async.h"),
        ("ParallelFor(", "Async/ParallelFor.h"),
        ("TFuture<", "Async/Future.h"),
        ("FReferenceSkeleton", "ReferenceSkeleton.h"),
        ("FBoneContainer", "BoneContainer.h"),
        ("IPluginManager::", "Interfaces/IPluginManager.h"),
        (
            "USkeletalMeshComponent>()",
            "Components/SkeletalMeshComponent.h",
        ),
        ("UAnimGraphNode_Base", "AnimGraphNode_Base.h"),
        ("UDeveloperSettings", "Engine/DeveloperSettings.h"),
    ];
    let files = all(&[".cpp", ".h"]);
    for (rel, text) in &files {
        if rel.ends_with("RsmtRigMath.h") {
            continue; // engine-free
        }
        let code = code(text);
        for (symbol, header) in uses {
            if code.contains(symbol) {
                assert!(
                    includes(text, header),
                    "{rel} uses {symbol} without {header}"
                );
            }
        }
    }
}

#[test]
fn build_files_list_the_modules_of_included_headers() {
    // (an engine header, the modules that a module including it must depend on)
    let needs: [(&str, &[&str]); 6] = [
        (
            "AnimGraphNode_Base.h",
            &["AnimGraph", "UnrealEd", "BlueprintGraph"],
        ),
        ("Engine/DeveloperSettings.h", &["DeveloperSettings"]),
        ("Interfaces/IPluginManager.h", &["Projects"]),
        ("Animation/AnimNodeBase.h", &["Engine"]),
        ("rsmt.h", &["RsmtLibrary"]),
        ("Async/ParallelFor.h", &["Core"]),
    ];
    let files = all(&[".cpp", ".h"]);
    for (rel, text) in &files {
        let module = module_of(rel);
        if module == "ThirdParty" {
            continue;
        }
        let build =
            std::fs::read_to_string(plugin().join(format!("Source/{module}/{module}.Build.cs")))
                .unwrap();
        for (header, modules) in needs {
            if !includes(text, header) {
                continue;
            }
            for m in modules {
                assert!(
                    build.contains(&format!("\"{m}\"")),
                    "{rel} includes {header}: {module}.Build.cs must list {m}"
                );
            }
        }
    }
}

fn source(rel: &str) -> String {
    std::fs::read_to_string(plugin().join(rel)).unwrap()
}

#[test]
fn issue_23_fixes_stay() {
    let component = source("Source/Rsmt/Private/RsmtCharacterComponent.cpp");
    assert!(
        component.contains(
            "Mesh->GetComponentTransform().GetRelativeTransform(GetOwner()->GetActorTransform())"
        ),
        "actor space is the mesh's transform relative to the actor"
    );
    assert!(
        !component.contains("Mesh->GetRelativeTransform()"),
        "relative to the parent component is not actor space"
    );
    assert!(component.contains("Mesh->AddTickPrerequisiteComponent(this)"));
    let settings = source("Source/Rsmt/Public/RsmtSettings.h");
    assert!(
        settings.contains("GetCategoryName() const override { return FName(TEXT(\"Plugins\")); }")
    );
    let paths = source("Source/Rsmt/Private/RsmtSettings.cpp");
    assert!(paths.contains("FPaths::ConvertRelativePathToFull"));
    let readme = std::fs::read_to_string(plugin().join("../README.md")).unwrap();
    assert!(readme.contains("Project Settings → Plugins → rsmt"));
    assert!(!readme.contains("Project Settings → Game"));
    let subsystem = source("Source/Rsmt/Private/RsmtSubsystem.cpp");
    assert!(subsystem.contains("Async(EAsyncExecution::ThreadPool"));
    assert!(
        !subsystem.contains("Model = MoveTemp(Loaded).value();"),
        "the game thread does not load"
    );
}
